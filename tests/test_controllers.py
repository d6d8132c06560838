"""The controller registry (pinadapt.controllers): names, lazy imports, registration."""

from __future__ import annotations

import pytest

from fresh_python import run_python
from pinadapt.controllers import BUILTIN, CONTROLLERS, Controller, make_controller, register


def test_every_builtin_name_is_its_class_name():
    for name in BUILTIN:
        cls = CONTROLLERS[name]
        assert issubclass(cls, Controller) and cls.name == name


def test_registry_is_a_mapping_in_registration_order():
    assert list(CONTROLLERS)[: len(BUILTIN)] == list(BUILTIN)
    assert len(CONTROLLERS) >= len(BUILTIN)
    assert "pd" in CONTROLLERS and "nope" not in CONTROLLERS
    assert CONTROLLERS.get("nope") is None
    assert dict(CONTROLLERS.items())["pd"] is CONTROLLERS["pd"]
    with pytest.raises(KeyError):
        CONTROLLERS["nope"]


def test_register_adds_a_class_and_make_controller_finds_it(puma):
    base = CONTROLLERS["pd"]

    class Mine(base):  # type: ignore[misc, valid-type]
        name = "mine-test"

    try:
        assert register(Mine) is Mine and CONTROLLERS["mine-test"] is Mine
        assert isinstance(make_controller("mine-test", puma), Mine)
    finally:
        del CONTROLLERS["mine-test"]
    assert "mine-test" not in CONTROLLERS


def test_the_classes_are_module_attributes():
    import pinadapt.controllers as c

    assert c.PaperAdaptive is CONTROLLERS["adaptive"] and c.TVLQRAnalytic is CONTROLLERS["tvlqr-analytic"]
    with pytest.raises(AttributeError):
        c.NoSuchController  # noqa: B018


def test_looking_up_the_pd_imports_no_other_controller():
    code = (
        "import sys; from pinadapt.controllers import CONTROLLERS\n"
        "assert 'adaptive' in CONTROLLERS and sorted(CONTROLLERS)\n"
        "CONTROLLERS['pd']\n"
        "print(sorted(m for m in sys.modules if m.startswith('pinadapt.controllers.')))"
    )
    loaded = eval(run_python(code)[-1])
    assert "pinadapt.controllers.pd" in loaded
    assert not {"adaptive", "analytic", "residual", "dob", "slotine_li"} & {m.rsplit(".", 1)[1] for m in loaded}
