"""``resolution.model_checks``: model files the controller cannot run, or
that are not physical, are refused naming ``robot.model`` and the reason;
the arms the project runs pass.  Small URDF (and one SDFormat) files are
generated here."""

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import SpatialInertia, UnitInertia

from drake_anc import scenario as sc
from drake_anc.paths import example_robot_data_dir
from drake_anc.resolution import model_checks as mc
from drake_anc.resolution.robot_model import parse_model

needs_erd = pytest.mark.skipif(example_robot_data_dir() is None,
                               reason="example-robot-data is not installed (pip install example-robot-data)")

AXES = ("0 0 1", "0 1 0", "0 1 0", "1 0 0", "0 1 0", "1 0 0", "0 0 1")
UNIT = (0.01, 0.01, 0.01)


def inertial(mass, moments):
    a, b, c = moments
    return (f'<inertial><mass value="{mass}"/><inertia ixx="{a}" iyy="{b}" izz="{c}" ixy="0" ixz="0" iyz="0"/>'
            f'</inertial>')


def arm_urdf(joints=6, masses=None, moments=None, loop=False):
    """A serial arm ``l0`` (base) ... ``l<joints>`` of revolute joints
    ``j1`` ...; ``loop`` adds a rod from ``l0`` to ``l2`` (a parallel linkage)."""
    masses = [1.0] * (joints + 1) if masses is None else masses
    moments = [UNIT] * (joints + 1) if moments is None else moments
    out = ['<?xml version="1.0"?>', '<robot name="arm">']
    out += [f'<link name="l{i}">{inertial(masses[i], moments[i])}</link>' for i in range(joints + 1)]
    out += [f'<joint name="j{i + 1}" type="revolute"><parent link="l{i}"/><child link="l{i + 1}"/>'
            f'<origin xyz="0 0.05 0.2"/><axis xyz="{AXES[i % 7]}"/>'
            f'<limit lower="-3" upper="3" effort="10" velocity="1"/></joint>' for i in range(joints)]
    if loop:
        out.append(f'<link name="rod">{inertial(1.0, UNIT)}</link>')
        out.append('<joint name="rod_base" type="revolute"><parent link="l0"/><child link="rod"/>'
                   '<axis xyz="0 1 0"/></joint>')
        out.append('<joint name="rod_tip" type="revolute"><parent link="rod"/><child link="l2"/>'
                   '<axis xyz="0 1 0"/></joint>')
    out.append("</robot>")
    return "\n".join(out)


@pytest.fixture
def model(tmp_path):
    """Writes a model file and parses it as the resolver does: returns
    ``(plant (not finalized), instance, config)``."""
    def model(text, joints=6, name="arm.urdf", end_effector=None, plain=False):
        path = tmp_path / name
        path.write_text(text)
        config = sc.RobotConfig(model=str(path), end_effector_frame=end_effector or f"l{joints}",
                                initial_positions=[0.1] * joints)
        plant = MultibodyPlant(0.0)
        if plain:  # Drake's own parse (the project's refuses what check_declared_inertias finds)
            (instance,) = Parser(plant).AddModels(str(path))
        else:
            instance = parse_model(plant, config.model, config)
        return plant, instance, config
    return model


def every_check(plant, instance, config):
    """The checks in the order the resolver calls them (module docstring)."""
    mc.check_no_loops(plant, instance, config)
    mc.check_chain_length(plant, instance, config)
    mc.check_inertias(plant, instance, config)
    if not plant.is_finalized():
        plant.Finalize()
    mc.check_mass_matrix(plant, instance, config)


def test_a_serial_arm_with_physical_links_passes_every_check_finalized_or_not(model):
    every_check(*model(arm_urdf()))
    plant, instance, config = model(arm_urdf(), name="again.urdf")
    plant.Finalize()
    mc.check_no_loops(plant, instance, config)
    mc.check_chain_length(plant, instance, config)
    mc.check_inertias(plant, instance, config)
    mc.check_mass_matrix(plant, instance, config)


def test_a_closed_loop_is_refused_before_drake_fails_on_it(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(arm_urdf(loop=True))
    config = sc.RobotConfig(model=str(path), end_effector_frame="l6", initial_positions=[0.1] * 6)
    # The resolver's parse refuses it (check_no_loops right after parsing).
    with pytest.raises(sc.ScenarioError, match=r"^robot\.model: .* closed kinematic loop: link 'l2' is the child "
                                               r"of 2 joints \('j2', 'rod_tip'\)"):
        parse_model(MultibodyPlant(0.0), config.model, config)
    # What happened without the check: Drake's Finalize refuses the loop with
    # a RuntimeError (the apps' "internal error", exit 1).
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(path))
    with pytest.raises(RuntimeError, match="loops"):
        plant.Finalize()


def test_an_arm_of_five_joints_is_refused_naming_them(model):
    plant, instance, config = model(arm_urdf(joints=5), joints=5)
    with pytest.raises(sc.ScenarioError, match=r"^robot\.model: .* has 5 joint\(s\) on the chain to 'l5' "
                                               r"\(j1, j2, j3, j4, j5\); the task is 6-D .* at least 6$"):
        mc.check_chain_length(plant, instance, config)
    # Six joints, but the end effector on the fifth link: five on its chain.
    plant, instance, config = model(arm_urdf(), name="six.urdf", end_effector="l5")
    with pytest.raises(sc.ScenarioError, match="has 5 joint"):
        mc.check_chain_length(plant, instance, config)


def test_a_negative_mass_is_refused_naming_the_link_although_drakes_parser_hides_it(model):
    masses = [1.0, 1.0, 1.0, -1.0, 1.0, 1.0, 1.0]
    plant, instance, config = model(arm_urdf(masses=masses), plain=True)
    # Drake's parser warns and puts a 1 kg default in its place: the plant
    # alone cannot tell (the reason the check reads the file).
    assert plant.GetBodyByName("l3").default_mass() == pytest.approx(1.0)
    assert plant.GetBodyByName("l3").default_spatial_inertia().IsPhysicallyValid()
    with pytest.raises(sc.ScenarioError, match=r"^robot\.model: .*: link 'l3' has mass -1 kg \(must be >= 0\)"):
        mc.check_inertias(plant, instance, config)


def test_an_inertia_violating_the_triangle_inequality_is_refused_naming_the_link(model):
    moments = [UNIT] * 4 + [(0.01, 0.01, 0.05)] + [UNIT] * 2
    plant, instance, config = model(arm_urdf(moments=moments), plain=True)
    with pytest.raises(sc.ScenarioError, match=r"link 'l4' has principal moments of inertia 0\.01, 0\.01, 0\.05 "
                                               r"kg m\^2, which violate the triangle inequality"):
        mc.check_inertias(plant, instance, config)
    moments = [UNIT] * 2 + [(-0.01, 0.01, 0.01)] + [UNIT] * 4
    plant, instance, config = model(arm_urdf(moments=moments), name="negative.urdf", plain=True)
    with pytest.raises(sc.ScenarioError, match=r"link 'l2' has a negative principal moment"):
        mc.check_inertias(plant, instance, config)


def test_a_model_of_massless_links_is_refused(model):
    plant, instance, config = model(arm_urdf(masses=[0.0] * 7, moments=[(0.0, 0.0, 0.0)] * 7), plain=True)
    with pytest.raises(sc.ScenarioError, match=r"^robot\.model: .*: every link has zero mass"):
        mc.check_inertias(plant, instance, config)


def test_a_joint_that_moves_only_massless_links_is_refused_by_the_mass_matrix(model):
    masses, moments = [1.0] * 6 + [0.0], [UNIT] * 6 + [(0.0, 0.0, 0.0)]
    plant, instance, config = model(arm_urdf(masses=masses, moments=moments))
    mc.check_inertias(plant, instance, config)  # each link is physical (a massless one is)
    plant.Finalize()
    with pytest.raises(sc.ScenarioError, match=r"M\(theta\) at the initial positions is singular \(joint\(s\) "
                                               r"'j6' move only massless links\)"):
        mc.check_mass_matrix(plant, instance, config)


def test_an_impossible_body_added_to_the_plant_is_refused_by_drakes_own_check(model):
    plant, instance, config = model(arm_urdf())
    bad = SpatialInertia(-2.0, np.zeros(3), UnitInertia(0.01, 0.01, 0.01), skip_validity_check=True)
    plant.AddRigidBody("ballast", instance, bad)
    with pytest.raises(sc.ScenarioError, match=r"link 'ballast' has an inertia that is not physically valid "
                                               r"\(mass -2 kg\)"):
        mc.check_inertias(plant, instance, config)


def test_sdformat_inertials_are_read_too(tmp_path):
    path = tmp_path / "arm.sdf"
    path.write_text("""<?xml version="1.0"?>
<sdf version="1.9"><model name="arm">
  <link name="base"><inertial><mass>2</mass><inertia><ixx>0.1</ixx><iyy>0.1</iyy><izz>0.1</izz></inertia>
  </inertial></link>
  <link name="heavy"><inertial><mass>-3</mass></inertial></link>
  <link name="odd"><inertial><mass>1</mass><inertia><ixx>0.01</ixx><iyy>0.01</iyy><izz>0.05</izz>
  </inertia></inertial></link>
</model></sdf>""")
    declared = {name: (m, I) for name, m, I in mc.declared_inertias(str(path))}
    assert declared["base"][0] == 2.0 and np.allclose(np.diag(declared["base"][1]), 0.1)
    assert declared["heavy"][0] == -3.0
    assert np.allclose(np.diag(declared["odd"][1]), [0.01, 0.01, 0.05])


@needs_erd
@pytest.mark.parametrize("url, frame, joints", [
    (sc.PUMA560_URL, "link6", 6),
    ("package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf", "tool0", 6),
    ("package://example-robot-data/robots/panda_description/urdf/panda.urdf", "panda_link8", 7),
    ("package://example-robot-data/robots/xarm_description/urdf/xarm7.urdf", "link7", 7),
    ("package://example-robot-data/robots/z1_description/urdf/z1.urdf", "link06", 6),
])
def test_the_arms_the_project_runs_pass_every_check(url, frame, joints):
    config = sc.RobotConfig(model=url, end_effector_frame=frame, initial_positions=[0.3] * joints)
    plant = MultibodyPlant(0.0)
    instance = parse_model(plant, url, config)
    every_check(plant, instance, config)
    assert len(mc.declared_inertias(url)) >= joints  # the file was read (one inertial per moving link at least)


@needs_erd
def test_a_five_joint_arm_of_example_robot_data_is_refused():
    url = "package://example-robot-data/robots/so_arm_description/urdf/so100.urdf"  # SO-100: 5 joints and a jaw
    config = sc.RobotConfig(model=url, end_effector_frame="gripper", initial_positions=[0.0] * 5)
    plant = MultibodyPlant(0.0)
    instance = parse_model(plant, url, config)
    with pytest.raises(sc.ScenarioError, match=r"has 5 joint\(s\) on the chain to 'gripper' \(shoulder_pan, "
                                               r"shoulder_lift, elbow_flex, wrist_flex, wrist_roll\)"):
        mc.check_chain_length(plant, instance, config)


@pytest.mark.parametrize("case, words", [
    ("loop", "closed kinematic loop"),
    ("five_joints", "has 5 joint(s) on the chain to 'l5'"),
    ("negative_mass", "link 'l3' has mass -1 kg"),
    ("massless", "every link has zero mass"),
])
def test_the_app_refuses_an_impossible_model_in_one_line_exit_2(capsys, tmp_path, case, words):
    """Before: exit 1 "internal error" (the loop), three size errors then
    exit 1 (five joints), or a run that simulated and exited 0."""
    from app_support import assert_one_line, run_here
    from drake_anc.cli.common import EXIT_BAD_INPUT
    joints = 5 if case == "five_joints" else 6
    masses = [1.0, 1.0, 1.0, -1.0, 1.0, 1.0, 1.0] if case == "negative_mass" else [0.0] * 7 if case == "massless" \
        else None
    (tmp_path / "arm.urdf").write_text(arm_urdf(joints=joints, masses=masses, loop=case == "loop"))
    scenario = tmp_path / "arm.yaml"
    scenario.write_text(f"robot: {{model: {tmp_path / 'arm.urdf'}, end_effector_frame: l{joints}, "
                        f"initial_positions: {[0.1] * joints}}}\n")
    code, _, err = run_here(capsys, "simulate", "--scenario", scenario, "--graphviz", tmp_path / "d.dot")
    assert code == EXIT_BAD_INPUT, err
    assert_one_line(err, "robot.model", words)
    assert not (tmp_path / "d.dot").exists()


def test_a_study_of_a_five_joint_arm_exits_2_and_writes_nothing(capsys, tmp_path):
    """Before: three misleading size errors, then exit 4 with a study folder
    written (a sweep over the arm's runs, each raising)."""
    from app_support import assert_one_line, run_here, write_study
    from drake_anc.cli.common import EXIT_BAD_INPUT
    (tmp_path / "arm.urdf").write_text(arm_urdf(joints=5))
    (tmp_path / "arm.yaml").write_text(f"robot: {{model: {tmp_path / 'arm.urdf'}, end_effector_frame: l5, "
                                       f"initial_positions: {[0.1] * 5}}}\n")
    study = write_study(tmp_path, "name: five\nbase_scenario: arm.yaml\noverrides: {duration: 0.2}\n"
                                  "steady_after: 0.1\ngrid:\n  robot.payload_mass: [0.0, 1.5]\n")
    out = tmp_path / "sweep"
    code, _, err = run_here(capsys, "sweep", "--study", study, "--out", out, "--workers", "0", "--quiet")
    assert code == EXIT_BAD_INPUT, err
    assert_one_line(err, "robot.model", "has 5 joint(s) on the chain to 'l5'", "needs at least 6")
    assert not out.exists()
