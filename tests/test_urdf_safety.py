"""Loading a URDF never executes, expands or fetches anything, and reads meshes only under the allowed folders.

Oracle for the mesh paths: ``os.path.realpath`` of the path Pinocchio's ``retrieveResourcePath`` would build
(``dir/pkg/rel`` for ``package://pkg/rel``, ``dir/rel`` for a relative path, the path itself otherwise).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from pinadapt import urdf_safety
from pinadapt.exceptions import InvalidParameterError, ModelError
from pinadapt.model import RobotModel, load_robot
from pinadapt.urdf_safety import check_urdf, mesh_candidates

LINK = (
    '<link name="l1"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>'
    "</inertial>{visual}</link>"
)


def urdf(*meshes: str) -> str:
    """A one-joint URDF whose moving link has one visual per mesh filename."""
    visual = "".join(f'<visual><geometry><mesh filename="{m}"/></geometry></visual>' for m in meshes)
    return (
        '<?xml version="1.0"?>\n<robot name="one"><link name="base"/>'
        '<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>'
        '<limit lower="-3" upper="3" effort="100" velocity="10"/></joint>' + LINK.format(visual=visual) + "</robot>\n"
    )


@pytest.fixture
def tree(tmp_path):
    """tmp/robot/one.urdf, tmp/robot/meshes/a.stl, tmp/pkgs/mypkg/meshes/b.stl, tmp/secret (outside)."""
    (tmp_path / "robot" / "meshes").mkdir(parents=True)
    (tmp_path / "robot" / "meshes" / "a.stl").write_text("solid a\nendsolid a\n")
    (tmp_path / "pkgs" / "mypkg" / "meshes").mkdir(parents=True)
    (tmp_path / "pkgs" / "mypkg" / "meshes" / "b.stl").write_text("solid b\nendsolid b\n")
    (tmp_path / "secret").write_text("not a mesh\n")
    return tmp_path


def test_entity_bomb_is_refused_before_any_parser_sees_it(tmp_path, monkeypatch):
    lol = ['<!ENTITY a "lol">'] + [f'<!ENTITY {chr(98 + i)} "{("&" + chr(97 + i) + ";") * 10}">' for i in range(9)]
    text = "<?xml version='1.0'?>\n<!DOCTYPE robot [\n" + "\n".join(lol) + "\n]>\n<robot name='x'>&j;</robot>\n"
    p = tmp_path / "lol.urdf"
    p.write_text(text)

    def no_parse(*a, **k):
        raise AssertionError("the XML was parsed")

    monkeypatch.setattr(urdf_safety.ET, "fromstring", no_parse)
    with pytest.raises(ModelError, match=r"DTD/entity.*line 2"):
        check_urdf(text, p)
    with pytest.raises(ModelError, match="DTD/entity"):
        RobotModel.from_urdf(p)


@pytest.mark.parametrize(
    "decl",
    [
        '<!DOCTYPE robot [<!ENTITY x SYSTEM "file:///etc/passwd">]>',  # external entity
        '<!doctype robot SYSTEM "http://example.invalid/robot.dtd">',  # external DTD, lower case
        "<! ENTITY x 'y'>",
    ],
)
def test_dtd_and_external_entities_are_refused(decl, tmp_path):
    text = f"<?xml version='1.0'?>\n{decl}\n<robot name='x'><link name='a'/></robot>\n"
    with pytest.raises(ModelError, match="DTD/entity"):
        check_urdf(text, tmp_path / "x.urdf")


def test_xacro_is_never_run(tmp_path):
    text = (
        '<robot name="x" xmlns:xacro="http://www.ros.org/wiki/xacro">'
        "<xacro:property name=\"p\" value=\"$(eval __import__('os').system('touch pwned'))\"/></robot>"
    )
    with pytest.raises(ModelError, match="xacro:property.*never runs xacro"):
        check_urdf(text, tmp_path / "x.urdf")
    # an already expanded file may keep the namespace declaration: that alone is fine
    check_urdf('<robot name="x" xmlns:xacro="http://www.ros.org/wiki/xacro"><link name="a"/></robot>', tmp_path)


def test_meshes_inside_the_allowed_folders_resolve_like_pinocchio(tree):
    u = tree / "robot" / "one.urdf"
    pk = tree / "pkgs"
    assert check_urdf(urdf("meshes/a.stl"), u) == [os.path.realpath(tree / "robot/meshes/a.stl")]
    assert check_urdf(urdf(f"file://{tree}/robot/meshes/a.stl"), u) == [os.path.realpath(tree / "robot/meshes/a.stl")]
    got = check_urdf(urdf("package://mypkg/meshes/b.stl", "model://mypkg/meshes/b.stl"), u, [pk])
    assert got == [os.path.realpath(pk / "mypkg/meshes/b.stl")] * 2
    # one candidate per package folder, each inside its folder
    two = check_urdf(urdf("package://mypkg/meshes/b.stl"), u, [pk, tree / "robot"])
    assert two == [os.path.realpath(pk / "mypkg/meshes/b.stl"), os.path.realpath(tree / "robot/mypkg/meshes/b.stl")]
    # a mesh that does not exist is not an error (the dynamics load without it)
    assert check_urdf(urdf("meshes/missing.stl"), u) == [os.path.realpath(tree / "robot/meshes/missing.stl")]


@pytest.mark.parametrize(
    ("mesh", "dirs"),
    [
        ("../secret", None),  # relative traversal
        ("meshes/../../secret", None),
        ("/etc/passwd", None),  # absolute
        ("file:///etc/passwd", None),
        ("file://../secret", None),
        ("package://mypkg/../../secret", ["pkgs"]),  # traversal through a package URL
        ("package://../secret", ["pkgs"]),
        ("model://mypkg/../../../etc/passwd", ["pkgs"]),
        ("meshes/a.stl", ["pkgs"]),  # pkgs/meshes is a symbolic link to a folder outside pkgs
    ],
)
def test_meshes_outside_are_refused_naming_mesh_and_folders(mesh, dirs, tree, monkeypatch):
    monkeypatch.chdir(tree / "robot")
    u = tree / "robot" / "one.urdf"
    pkg = [tree / d for d in dirs] if dirs else None
    allowed = [os.path.realpath(p) for p in (pkg or [tree / "robot"])]
    if mesh == "meshes/a.stl":  # inside the URDF's folder, but that folder is not allowed once dirs are given
        (tree / "pkgs" / "meshes").symlink_to(tree / "robot" / "meshes")
    with pytest.raises(ModelError) as info:
        check_urdf(urdf("meshes/a.stl", mesh) if mesh != "meshes/a.stl" else urdf(mesh), u, pkg)
    msg = str(info.value)
    assert repr(mesh) in msg and "outside the allowed folders" in msg
    assert all(repr(a) in msg for a in allowed)


def test_a_symlink_out_of_the_package_folder_is_refused(tree):
    (tree / "robot" / "meshes" / "link.stl").symlink_to(tree / "secret")
    with pytest.raises(ModelError, match="link.stl.*outside"):
        check_urdf(urdf("meshes/link.stl"), tree / "robot" / "one.urdf")


def test_other_schemes_and_missing_filenames_are_refused(tree):
    u = tree / "robot" / "one.urdf"
    for mesh in ("http://example.invalid/m.stl", "https://example.invalid/m.stl", "ftp://x/m.stl"):
        with pytest.raises(ModelError, match="scheme .* is not accepted"):
            check_urdf(urdf(mesh), u)
    with pytest.raises(ModelError, match="no filename"):
        check_urdf(urdf("").replace(' filename=""', ""), u)
    with pytest.raises(ModelError, match="not accepted"):
        mesh_candidates("gopher://x", [str(tree)])


def test_package_dirs_must_be_folders(tree):
    with pytest.raises(InvalidParameterError, match="not a folder"):
        check_urdf(urdf(), tree / "robot" / "one.urdf", [tree / "secret"])
    with pytest.raises(InvalidParameterError, match="not a folder"):
        check_urdf(urdf(), tree / "robot" / "one.urdf", [tree / "nowhere"])


def test_from_urdf_checks_before_pinocchio_reads_the_file(tree, monkeypatch):
    import pinocchio as pin

    good, bad = tree / "robot" / "good.urdf", tree / "robot" / "bad.urdf"
    good.write_text(urdf("meshes/a.stl"))
    bad.write_text(urdf("../secret"))
    robot = RobotModel.from_urdf(good)
    assert robot.nv == 1
    load_robot(good, package_dirs=[tree / "robot"])

    def never(*a, **k):
        raise AssertionError("Pinocchio read a refused URDF")

    monkeypatch.setattr(pin, "buildModelFromUrdf", never)
    with pytest.raises(ModelError, match="outside the allowed folders"):
        RobotModel.from_urdf(bad)


def test_the_shipped_robots_pass():
    from pinadapt.model import puma3_urdf_path

    p = puma3_urdf_path()
    assert check_urdf(p.read_text(), p) == []  # the PUMA has no meshes
    erd = pytest.importorskip("example_robot_data")
    from example_robot_data.robots_loader import UR5Loader

    loader = UR5Loader(verbose=False)
    share = Path(loader.model_path).resolve().parent  # example-robot-data/robots -> the folder above holds the pkg
    text = Path(loader.df_path).read_text()
    meshes = check_urdf(text, loader.df_path, [share.parent])
    assert meshes and all(Path(m).is_file() for m in meshes)  # every UR5 mesh resolves inside, and exists
    assert erd is not None
