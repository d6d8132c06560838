"""``pinadapt simulate``, called in-process through ``pinadapt.cli.main``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fresh_python import run_python
from pinadapt import SimulationResult, SimulationSettings, compute_metrics
from pinadapt.cli import main

PER_JOINT = ("max_error_deg", "max_error_mm", "final_error_mm", "rms_error_deg", "peak_torque_nm")


def simulate(tmp_path, *args, name="out"):
    """Run ``pinadapt simulate`` with ``args``; returns (exit status, JSON payload)."""
    out = tmp_path / f"{name}.json"
    status = main(["simulate", *args, "--json", str(out)])
    return status, json.loads(out.read_text()) if out.exists() else None


@pytest.fixture(scope="module")
def loaded(tmp_path_factory):
    """The issue's command: PD, the paper's maximum load, T = 1 ms, with --json and --save."""
    d = tmp_path_factory.mktemp("cli")
    argv = ["--robot", "puma3", "--controller", "pd", "--payload", "2.3", "--period", "0.001"]
    status = main(["simulate", *argv, "--json", str(d / "out.json"), "--save", str(d / "run.npz")])
    return status, json.loads((d / "out.json").read_text()), d / "run.npz"


def test_json_keys_and_types(loaded):
    status, out, _ = loaded
    assert status == 0
    for k in PER_JOINT:
        assert isinstance(out[k], list) and len(out[k]) == 3 and all(isinstance(x, float) for x in out[k]), k
    assert isinstance(out["saturated_steps"], int)
    assert out["diverged"] is False and out["reason"] == ""
    assert isinstance(out["wall_time_s"], float) and out["wall_time_s"] > 0.0
    assert np.isfinite(out["ee_max_error_mm"]) and out["ee_max_error_mm"] > 0.0  # from forward kinematics
    np.testing.assert_allclose(out["max_error_mm"], np.radians(out["max_error_deg"]) * [1e3, 1e3, 5e2])


def test_settings_echo_every_parameter(loaded):
    s = loaded[1]["settings"]
    for name in SimulationSettings.__dataclass_fields__:
        assert name in s, name
    assert s["robot"] == "puma3" and s["controller"] == "pd"
    assert s["payload"] == 2.3 and s["period"] == 0.001 and s["trajectory"] == "paper"
    assert s["payload_frame"] == "tool" and s["inertia_scale"] == [1.1, 0.9, 1.1]  # the values used
    assert s["Kp"] == [100.0] * 3 and s["Kv"] == [20.0] * 3 and s["seed"] == 0 and s["saturate"] is True


def test_json_is_strict(tmp_path):
    # no NaN or Infinity tokens: every value parses under a strict reader
    status, _ = simulate(tmp_path, "--period", "0.005")
    text = (tmp_path / "out.json").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert status == 0


def test_save_loads_back(loaded):
    _, out, npz = loaded
    res = SimulationResult.load(npz)
    assert res.steps == 1000 and not res.diverged
    assert res.settings == out["settings"]
    m = compute_metrics(res)
    np.testing.assert_allclose(m.max_error_deg, out["max_error_deg"], rtol=1e-12)
    np.testing.assert_allclose(m.peak_torque_nm, out["peak_torque_nm"], rtol=1e-12)


def test_prints_a_table(tmp_path, capsys):
    assert main(["simulate", "--period", "0.005"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("puma3 / pd") and "max |e| mm" in lines[1]  # the paper's radii: its mm columns
    assert [ln.split()[0] for ln in lines[2:5]] == ["1", "2", "3"]
    assert all(ln.split()[2] == "deg" for ln in lines[2:5])


def test_another_arm_gets_the_end_effector_error_not_link_radii(capsys):
    assert main(["simulate", "--robot", "ur5", "--duration", "0.1", "--payload", "0.5"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "max |e| mm" not in lines[1] and "final |e|" in lines[1]
    assert any(
        ln.startswith("end effector: max error") and ln.endswith("(forward kinematics of the payload frame)")
        for ln in lines
    )


def test_options_change_the_run(tmp_path, loaded):
    T = ["--period", "0.002"]
    _, base = simulate(tmp_path, *T, "--payload", "2.3", name="base")
    _, quintic = simulate(tmp_path, *T, "--payload", "2.3", "--trajectory", "quintic", name="quintic")
    _, perfect = simulate(tmp_path, *T, "--inertia-scale", "1", "1", "1", name="perfect")
    _, nominal = simulate(tmp_path, *T, name="nominal")
    _, dh3 = simulate(tmp_path, *T, "--payload", "2.3", "--payload-frame", "dh3", name="dh3")
    assert quintic["settings"]["trajectory"] == "quintic" and quintic["max_error_deg"] != base["max_error_deg"]
    assert perfect["settings"]["inertia_scale"] == [1.0, 1.0, 1.0]
    assert all(p < n for p, n in zip(perfect["max_error_deg"], nominal["max_error_deg"], strict=True))
    assert dh3["settings"]["payload_frame"] == "dh3"
    assert dh3["max_error_deg"][2] < base["max_error_deg"][2]  # the payload at the elbow does not load joint 3


def test_seed(tmp_path):
    noisy = ["--period", "0.005", "--noise", "1e-4", "1e-3"]
    _, a = simulate(tmp_path, *noisy, "--seed", "3", name="a")
    _, b = simulate(tmp_path, *noisy, "--seed", "3", name="b")
    _, c = simulate(tmp_path, *noisy, "--seed", "4", name="c")
    assert a["settings"]["seed"] == 3 and c["settings"]["seed"] == 4
    assert a["max_error_deg"] == b["max_error_deg"]
    assert a["max_error_deg"] != c["max_error_deg"]


@pytest.mark.parametrize(
    "args, word",
    [
        (["--period", "-0.001"], "period"),
        (["--period", "0"], "period"),
        (["--period", "nan"], "period"),
        (["--period", "5"], "period"),  # longer than the run
        (["--payload", "-1"], "payload"),
        (["--payload", "inf"], "payload"),
        (["--substeps", "0"], "substeps"),
        (["--trajectory", "cubic"], "trajectory"),
        (["--controller", "pid"], "controller"),
        (["--robot", "nope"], "robot"),
        (["--payload-frame", "nowhere", "--payload", "1"], "frame"),
        (["--inertia-scale", "1", "1"], "inertia"),
        (["--inertia-scale", "1", "0", "1"], "inertia"),
        (["--q0", "0", "0"], "q0"),
        (["--quantization", "-1"], "quantization"),
        (["--motion-duration", "0"], "motion-duration"),
        (["--Kp", "3", "--controller", "adaptive"], "Kp"),
        (["--urdf", "/nonexistent/arm.urdf"], "arm.urdf"),
    ],
)
def test_bad_values_exit_2_with_one_line(tmp_path, capsys, args, word):
    status, out = simulate(tmp_path, *args)
    err = capsys.readouterr().err
    assert status == 2 and out is None
    assert len(err.strip().splitlines()) == 1 and word in err, err
    assert "Traceback" not in err and err.startswith("pinadapt simulate: error:")


@pytest.mark.parametrize("args", [["--period", "abc"], ["--seed", "1.5"], ["--bogus"]])
def test_usage_errors_exit_2_with_one_line(tmp_path, capsys, args):
    with pytest.raises(SystemExit) as info:
        main(["simulate", *args])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


def test_unwritable_output_is_refused_before_the_run(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    status = main(["simulate", "--json", str(tmp_path / "file" / "out.json")])
    err = capsys.readouterr()
    assert status == 2 and "--json" in err.err and err.out == ""  # refused before anything ran


def test_a_prismatic_joint_is_printed_in_mm_and_newtons(tmp_path, capsys):
    """Units per joint type: a prismatic joint's error is metres (printed in mm), its effort newtons."""
    import json

    link = '<link name="{n}"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>'  # noqa: E501
    urdf = tmp_path / "rp.urdf"
    urdf.write_text(
        '<robot name="rp"><link name="base"/>'
        '<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>'
        '<limit lower="-3" upper="3" effort="100" velocity="10"/></joint>' + link.format(n="l1") + '<joint name="j2" '
        'type="prismatic"><parent link="l1"/><child link="l2"/><origin xyz="0.3 0 0"/><axis xyz="1 0 0"/>'
        '<limit lower="-0.2" upper="0.2" effort="200" velocity="1"/></joint>' + link.format(n="l2") + "</robot>"
    )
    out = tmp_path / "m.json"
    assert main(["simulate", "--urdf", str(urdf), "--duration", "0.2", "--payload", "0.2", "--json", str(out)]) == 0
    rows = capsys.readouterr().out.splitlines()[2:4]
    assert rows[0].split()[2] == "deg" and rows[0].endswith("N m")
    assert rows[1].split()[2] == "mm" and rows[1].endswith(" N")
    assert "max |e| mm" not in capsys.readouterr().out  # link-radius columns are the paper's PUMA's only
    assert json.loads(out.read_text())["joint_units"] == ["rad", "m"]


_LOADED = (
    "import sys; from pinadapt.cli import main\ntry:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
    "heavy = {{'numpy', 'pinocchio', 'scipy', 'matplotlib', 'meshcat'}}\n"
    "print(sorted({{m.split('.')[0] for m in sys.modules}} & heavy))"
)


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--help"], []),  # the subcommands by name and help only
        (["simulate", "--controller", "pd", "--duration", "0.01"], ["numpy", "pinocchio"]),
    ],
)
def test_a_command_loads_only_what_it_uses(argv, expected):
    assert run_python(_LOADED.format(argv=argv))[-1] == repr(expected)


@pytest.mark.parametrize("preset", [False, True])
def test_a_pd_run_loads_no_other_controller_and_caps_numpys_blas(preset):
    # preset: the environment starts every BLAS library at one thread (as `pinadapt bench` sets it for its
    # subprocesses), so threadpoolctl is not needed; otherwise it caps numpy's OpenBLAS, loaded before the limit
    import os

    from pinadapt.blas import THREAD_VARIABLES

    code = (
        "import sys; from pinadapt.cli import main\n"
        "assert main(['simulate', '--controller', 'pd', '--duration', '0.01']) == 0\n"
        "print(sorted(m for m in sys.modules if m.startswith('pinadapt.')), 'threadpoolctl' in sys.modules)\n"
        "from pinadapt.blas import blas_threads\n"
        "print(sorted({b['threads'] for b in blas_threads()}))"
    )
    names = {"PINADAPT_BLAS_THREADS", "OMP_NUM_THREADS", *(k for group in THREAD_VARIABLES for k in group)}
    env = {k: v for k, v in os.environ.items() if k not in names}  # the default: one thread
    if preset:
        env.update({k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")})
    *_, modules, threads = run_python(code, env=env)
    modules, threadpoolctl = modules.rsplit(" ", 1)
    loaded = set(eval(modules))
    assert "pinadapt.controllers.pd" in loaded
    assert not loaded & {
        "pinadapt.analysis", "pinadapt.identification", "pinadapt.controllers.adaptive",
        "pinadapt.controllers.analytic", "pinadapt.controllers.residual", "pinadapt.waypoints",
        "pinadapt.linearization", "pinadapt.io", "pinadapt.result_file", "pinadapt.cli.paper", "pinadapt.cli.view",
    }  # fmt: skip
    assert threadpoolctl == str(not preset)
    assert threads == "[1]"


def test_the_process_command_line_collects_again_after_the_start_up():
    # main() of the process's own command line: no collection while the modules load, then those objects frozen
    # out of later collections and the collector on again; main([...]) of a caller leaves it alone
    code = (
        "import gc, sys; from pinadapt.cli import main\n"
        "sys.argv = ['pinadapt', 'simulate', '--duration', '0.01']\n"
        "assert main() == 0\n"
        "print(gc.isenabled(), gc.get_freeze_count() > 0)\n"
        "gc.unfreeze(); assert main(['simulate', '--duration', '0.01']) == 0\n"
        "print(gc.isenabled(), gc.get_freeze_count())"
    )
    flags = [ln for ln in run_python(code) if ln.startswith(("True", "False"))]
    assert flags == ["True True", "True 0"]
