"""The arm of a scenario: its model file parsed, checked and described
(:class:`RobotModel`); every model-dependent error is a ``ScenarioError``
naming the field."""

from __future__ import annotations

import contextlib
import difflib
import functools
import logging
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.framework import DiagramBuilder
from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint, SpatialInertia, WeldJoint

from .. import scenario as sc
from ..core.chain import ChainError, SerialChain, base_parameters, chain_from_plant, inboard_joint, term_name
from ..paths import add_packages
from . import puma560
from .arm_defaults import PUMA_INITIAL_POSITIONS, PUMA_SECTION_V_ESTIMATE
from .model_checks import (MINIMUM_JOINTS, check_chain_length, check_declared_inertias, check_inertias,
                           check_mass_matrix, check_no_loops)

#: The PUMA 560's default uncertain entries (chain names) and their DH names.
PUMA_DH_NAMES = (("joint3.origin.x", "joint4.origin.x", "joint4.origin.z", "joint5.origin.z"), puma560.UNCERTAIN)

#: Link-side Coulomb levels of the models the project knows (the model file
#: cannot say them: URDF friction is symmetric, the PUMA's is not).
KNOWN_FRICTION = {sc.PUMA560_URL: puma560.coulomb_link_side}


@dataclass
class RobotModel:
    """A resolved ``robot`` section (module docstring)."""

    config: sc.RobotConfig
    url: str
    joint_names: tuple
    joint_lower: np.ndarray
    joint_upper: np.ndarray
    effort_limits: np.ndarray
    chain: SerialChain  # the controller's model: structure + known translations
    true_lengths: np.ndarray  # every translation, from the file
    parameter_names: tuple
    initial_estimate: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    coulomb_positive: np.ndarray
    coulomb_negative: np.ndarray
    initial_positions: np.ndarray
    disturbance_scale: float  # the paper's tau_ed on this arm: the given scale, or 1 (PUMA) / 0 (other arms)
    dropped_parameters: tuple = ()

    @property
    def n(self) -> int:
        return len(self.joint_names)

    @property
    def parameter_labels(self) -> tuple:
        """Short labels of the uncertain parameters for plots: the DH names
        ``a2, a3, d3, d4`` for the PUMA 560's default set, else the chain's."""
        if self.url == sc.PUMA560_URL and self.parameter_names == PUMA_DH_NAMES[0]:
            return PUMA_DH_NAMES[1]
        return self.parameter_names

    @property
    def true_phi(self) -> np.ndarray:
        """The model file's values of the uncertain entries (the simulation's
        truth; the controller never sees them)."""
        return self.true_lengths[self.chain.uncertain_index].copy()

    def joint_centre(self):
        """Middle and half width of each joint's range (a range without
        limits: centre 0, half width pi), for the secondary objective of (15)."""
        lo, hi = self.joint_lower, self.joint_upper
        finite = np.isfinite(lo) & np.isfinite(hi)
        return np.where(finite, 0.5 * (lo + hi), 0.0), np.where(finite, 0.5 * (hi - lo), np.pi)

    def true_chain(self) -> SerialChain:
        """The chain with the model file's translations (the simulation's truth:
        for the sensor and for checks, never for a controller)."""
        return SerialChain(self.chain.structure, self.true_lengths, [])

    @property
    def torque_limits(self):
        """The saturation of the commanded torque, or None."""
        if not self.config.torque_limits:
            return None
        values = np.asarray(self.config.torque_limit_values, dtype=float)
        return values if values.size else self.effort_limits

    def add_to_plant(self, plant, *, joint_limits=True, payload=True):
        """Parses the model into ``plant`` (not finalized), welds its root link
        at the base pose, adds the payload, removes Drake's clamp of the
        actuation at the file's effort limits (the station saturates only
        when asked), and, without ``joint_limits``, the position limits (a
        discrete plant enforces them, a continuous one ignores them).
        Returns the model instance."""
        instance = parse_model(plant, self.url, self.config)
        if not joint_limits:
            for index in plant.GetJointIndices(instance):
                joint = plant.get_joint(index)
                if joint.num_positions() == 1:
                    joint.set_position_limits([-np.inf], [np.inf])
        c = self.config
        if payload and c.payload_mass > 0:
            frame = plant.GetFrameByName(c.end_effector_frame, instance)
            body = plant.AddRigidBody("payload", instance, SpatialInertia.SolidSphereWithMass(c.payload_mass, 0.03))
            plant.WeldFrames(frame, body.body_frame(), RigidTransform(np.asarray(c.payload_position, dtype=float)))
        return instance

    def make_plant(self, time_step=0.0, *, payload=False):
        """A finalized MultibodyPlant of the model alone (no scene graph): the
        nominal model that baselines and design rules use (without the
        scenario's payload unless asked)."""
        plant = MultibodyPlant(time_step)
        self.add_to_plant(plant, payload=payload)
        plant.Finalize()
        return plant

    def end_effector_frame(self, plant):
        return plant.GetFrameByName(self.config.end_effector_frame)

    def start_pose(self):
        """The tool frame's pose in the world at the initial joint angles (the
        true model: what the sensor measures at t = 0), computed once (a
        controller's start-up checks ask for it at its first status)."""
        X_WE = self.__dict__.get("_X_WE_start")
        if X_WE is None:
            plant = self.make_plant()
            context = plant.CreateDefaultContext()
            plant.SetPositions(context, self.initial_positions)
            X_WE = tool_pose(plant, context, self.end_effector_frame(plant), self.config.tool_offset)
            self.__dict__["_X_WE_start"] = X_WE  # not a field: a cache
        return RigidTransform(X_WE)

    def mass_matrix(self, theta):
        return self.mass_matrices([theta])[0]

    def mass_matrices(self, thetas):
        """The design model's ``M(theta)`` at each of ``thetas`` (one plant)."""
        plant = self.make_plant()
        context = plant.CreateDefaultContext()
        out = []
        for theta in thetas:
            plant.SetPositions(context, np.asarray(theta, dtype=float))
            out.append(plant.CalcMassMatrix(context))
        return out


def tool_pose(plant, context, frame, tool_offset):
    return frame.CalcPoseInWorld(context) @ RigidTransform(np.asarray(tool_offset, dtype=float))


def parse_model(plant, url, config, *, keep_effort_limits=False):
    """Adds the model at ``url`` to ``plant`` (not finalized) as the
    controller's actuated serial arm; returns the model instance.

    * The project's own models (``package://drake_anc_models/...``) are parsed
      strictly, as they are: any warning is an error.  Other files are parsed
      leniently (their tags Drake does not know, such as URDF
      ``<safety_controller>``, are warnings, each shown once a process) and
      without their collision geometry (:func:`_model_text`): the task has
      no contact, and SceneGraph cannot take the ``.stl`` meshes most arm
      descriptions collide with.
    * The root link is welded to the world at the configured base pose
      (composed with the file's own weld to a ``world`` link, when it has one).
    * Every movable joint *off* the path from the world to
      ``config.end_effector_frame`` (a gripper's fingers) is locked, as a weld
      of the same name, at its default position; every revolute joint on the
      path without an actuator gets one (many URDFs have no
      ``<transmission>``), with the file's ``<limit effort>``; the actuators
      are ordered along the path (the actuation vector is the chain's torques).
    * Drake's clamp of the actuation at the effort limits is removed unless
      ``keep_effort_limits`` (the resolver reads them).
    """
    parser = Parser(plant)
    add_packages(parser.package_map())
    own = url.startswith("package://drake_anc_models/")
    where = f"robot.model: {url!r}"
    mimics, efforts = [], {}
    try:
        if own:
            parser.SetStrictParsing()  # our files: any warning is an error
            instances = parser.AddModelsFromUrl(url)
        else:
            path = _model_path(parser.package_map(), url)
            check_declared_inertias(config)  # before Drake's parser replaces an impossible one, with a warning
            text, kind, mimics, efforts = _model_text(path, where)
            with _drake_warnings_once(url):
                instances = (parser.AddModelsFromString(text, kind) if text is not None
                             else parser.AddModels(str(path)))
    except sc.ScenarioError:
        raise
    except Exception as e:  # noqa: BLE001 - Drake's parser raises RuntimeError with the reason
        raise sc.ScenarioError(f"{where} could not be parsed: {' '.join(str(e).split())}") from None
    if len(instances) != 1:
        raise sc.ScenarioError(f"{where} holds {len(instances)} models; give a file with one arm")
    (instance,) = instances
    check_no_loops(plant, instance, config)
    _weld_root(plant, instance, config, where)
    path_joints = _path_to(plant, instance, config.end_effector_frame)
    if path_joints is not None:
        on_path = {j.name() for j in path_joints}
        for joint, leader in mimics:
            if joint in on_path or leader in on_path:
                raise sc.ScenarioError(f"{where}: joint {joint!r} mimics {leader!r} on the chain to "
                                       f"{config.end_effector_frame!r}; the controller needs independent joints")
        _lock_joints_off(plant, instance, path_joints, where)
        _actuate(plant, path_joints, efforts)
    if not keep_effort_limits:
        plant.RemoveAllJointActuatorEffortLimits()
    return instance


def _model_path(package_map, url) -> Path:
    """The file of a ``package://`` / ``file://`` URL or a path."""
    if "://" in url:
        try:
            return Path(package_map.ResolveUrl(url))
        except Exception as e:  # noqa: BLE001 - RuntimeError naming the package
            raise sc.ScenarioError(f"robot.model: {url!r} cannot be found: {' '.join(str(e).split())}") from None
    path = Path(url)
    if not path.is_file():
        raise sc.ScenarioError(f"robot.model: {url!r} is not a file")
    return path.resolve()


def _model_text(path: Path, where: str):
    """A third-party URDF or SDFormat file made ready for the station: its
    ``<collision>`` elements removed, its file references that are paths
    made ``file://`` URLs (the text is parsed from a string), a URDF floating joint
    refused (Drake would drop it, leaving a free body), and its ``<mimic>``
    tags removed (each adds a coupler constraint, and Drake removes no joint
    from a plant with constraints; a mimicking joint is either locked off the
    chain or refused on it).  Returns ``(text, "urdf" | "sdf", [(joint,
    mimicked joint)], {joint: <limit effort>})``, or ``text = None`` for
    other formats and for a file Python's XML parser refuses (Drake then
    parses the file as it is and reports what is wrong with it)."""
    kind = path.suffix.lower().lstrip(".")
    if kind not in ("urdf", "sdf"):
        return None, kind, [], {}
    try:
        for prefix, uri in {ns for _, ns in ET.iterparse(path, events=("start-ns",))}:
            ET.register_namespace(prefix, uri)  # keep ``drake:`` (and other) prefixes as written
        root = ET.parse(path).getroot()
    except (ET.ParseError, ValueError):
        return None, kind, [], {}  # Drake reads the file itself (and says what is wrong with it)
    parents = {child: parent for parent in root.iter() for child in parent}
    for element in list(root.iter("collision")):
        parents[element].remove(element)
    base = path.parent

    def absolute(ref):  # Drake takes no bare path in a string, only URLs
        ref = ref.strip()
        return ref if "://" in ref else "file://" + str(base / ref)  # (an absolute ref stays itself)

    mimics, efforts = [], {}
    if kind == "urdf":
        for element in root.iter():
            if "filename" in element.attrib:
                element.set("filename", absolute(element.get("filename")))
        for joint in root.iter("joint"):
            if joint.get("type") == "floating":
                # Drake drops the joint and leaves the child free, which
                # would then be welded here: say so instead.
                raise sc.ScenarioError(
                    f"{where}: joint {joint.get('name')!r} is a floating joint; the "
                    f"controller needs a serial chain of revolute joints from a fixed base")
            for mimic in joint.findall("mimic"):
                mimics.append((joint.get("name"), mimic.get("joint")))
                joint.remove(mimic)
            limit = joint.find("limit")
            if limit is not None and limit.get("effort") is not None:
                try:
                    efforts[joint.get("name")] = float(limit.get("effort"))
                except ValueError:
                    pass  # Drake reports it
    else:
        for element in root.iter("uri"):
            if element.text:
                element.text = absolute(element.text)
    return ET.tostring(root, encoding="unicode"), kind, mimics, efforts


class _ParserNotes(logging.Filter):
    """Holds back Drake's parser warnings about a third-party model (tags it
    ignores, such as URDF ``<safety_controller>``): they are counted, and said
    in one line, once a process (``DRAKE_ANC_DEBUG=1`` shows each)."""

    def __init__(self):
        super().__init__()
        self.messages = []

    def filter(self, record):
        if record.levelno >= logging.ERROR:
            return True
        self.messages.append(record.getMessage())
        return False


_NOTED: set = set()


@contextlib.contextmanager
def _drake_warnings_once(url):
    logger = logging.getLogger("drake")
    if os.environ.get("DRAKE_ANC_DEBUG", "") not in ("", "0"):
        yield
        return
    notes = _ParserNotes()
    logger.addFilter(notes)
    try:
        yield
    finally:
        logger.removeFilter(notes)
    if notes.messages and url not in _NOTED:
        _NOTED.add(url)
        first = notes.messages[0].split("warning: ", 1)[-1]
        logger.warning(f"{url}: Drake's parser noted {len(notes.messages)} thing(s) it ignores (e.g. \"{first}\"); "
                       f"DRAKE_ANC_DEBUG=1 lists them")


def _weld_root(plant, instance, config, where):
    """Welds the model's root link to the world at the base pose; a weld the
    file already has to its ``world`` link is replaced by the base pose
    composed with it.  A root joined to the world by any other joint is left
    as it is (the chain refuses it, naming the joint)."""
    world = plant.world_body().index()
    roots = []
    for b in plant.GetBodyIndices(instance):
        joint = inboard_joint(plant, plant.get_body(b))
        if joint is None or joint.parent_body().index() == world:
            roots.append((plant.get_body(b), joint))
    if len(roots) != 1:
        raise sc.ScenarioError(f"{where} has {len(roots)} root links "
                               f"({', '.join(b.name() for b, _ in roots)}); give a file with one arm")
    ((root, joint),) = roots
    X_WB = RigidTransform(RotationMatrix(sc.rpy_degrees(config.base_rpy_deg)),
                          np.asarray(config.base_translation, dtype=float))
    name = "world_weld"
    if joint is not None:
        if not isinstance(joint, WeldJoint):
            return
        X_WB = X_WB @ (joint.frame_on_parent().GetFixedPoseInBodyFrame() @ joint.X_FM()
                       @ joint.frame_on_child().GetFixedPoseInBodyFrame().inverse())
        name = joint.name()
        plant.RemoveJoint(joint)
    plant.AddJoint(WeldJoint(name, plant.world_frame(), root.body_frame(), X_WB))


def _path_to(plant, instance, frame_name):
    """The joints from the world to the frame's body, or None when the model
    has no such frame (the resolver says so)."""
    if not plant.HasFrameNamed(frame_name, instance):
        return None
    body = plant.GetFrameByName(frame_name, instance).body()
    path = []
    while body.index() != plant.world_body().index():
        joint = inboard_joint(plant, body)
        if joint is None:
            return None  # cannot happen after _weld_root; the chain reports it
        path.append(joint)
        body = joint.parent_body()
    return path[::-1]


def _lock_joints_off(plant, instance, path_joints, where):
    """Every movable joint of the model not on the path becomes a weld at its
    default pose (keeping its name and frames)."""
    on_path = {j.index() for j in path_joints}
    off = [plant.get_joint(j) for j in plant.GetJointIndices(instance)]
    off = [j for j in off if j.index() not in on_path and j.num_velocities() > 0]
    if off and plant.num_constraints():
        raise sc.ScenarioError(f"{where}: joints {', '.join(j.name() for j in off)} are off the chain and "
                               f"would be locked, but the model has constraints; remove them from the file")
    actuated = {plant.get_joint_actuator(a).joint().index(): a for a in plant.GetJointActuatorIndices()}
    for joint in off:
        name, F, M, X_FM = joint.name(), joint.frame_on_parent(), joint.frame_on_child(), _default_pose(joint, where)
        if joint.index() in actuated:
            plant.RemoveJointActuator(plant.get_joint_actuator(actuated[joint.index()]))
        plant.RemoveJoint(joint)
        plant.AddJoint(WeldJoint(name, F, M, X_FM))


def _default_pose(joint, where):
    """``X_FM`` of a joint at its default position."""
    if isinstance(joint, RevoluteJoint):
        return RigidTransform(AngleAxis(joint.get_default_angle(), np.asarray(joint.revolute_axis(), dtype=float)),
                              np.zeros(3))
    if isinstance(joint, PrismaticJoint):
        return RigidTransform(joint.get_default_translation() * np.asarray(joint.translation_axis(), dtype=float))
    try:
        return joint.GetDefaultPose()
    except RuntimeError:
        raise sc.ScenarioError(f"{where}: joint {joint.name()!r} ({joint.type_name()}) is off the chain and "
                               f"cannot be locked; remove it from the file") from None


def _actuate(plant, path_joints, efforts):
    """An actuator on every revolute joint of the path that has none (effort
    limit from ``efforts``, else none), and the actuators in path order."""
    def actuators():
        return {plant.get_joint_actuator(a).joint().index(): plant.get_joint_actuator(a)
                for a in plant.GetJointActuatorIndices()}

    for joint in path_joints:
        if isinstance(joint, RevoluteJoint) and joint.index() not in actuators():
            plant.AddJointActuator(joint.name(), joint, efforts.get(joint.name(), np.inf))
    have = actuators()
    order = [have[j.index()] for j in path_joints if j.index() in have]
    if [a.index() for a in order] != sorted(a.index() for a in order):
        # The actuation vector follows the actuator indices: re-add in path order.
        saved = [(a.name(), a.joint(), a.effort_limit(), a.default_rotor_inertia(), a.default_gear_ratio())
                 for a in order]
        for a in order:
            plant.RemoveJointActuator(a)
        for name, joint, effort, rotor, gear in saved:
            a = plant.AddJointActuator(name, joint, effort)
            a.set_default_rotor_inertia(rotor)
            a.set_default_gear_ratio(gear)


def resolve_robot(config: sc.RobotConfig, minimum_joints: int = MINIMUM_JOINTS) -> RobotModel:
    """The :class:`RobotModel` of a checked ``robot`` section.

    Args:
        config: the scenario's ``robot`` section (field rules already passed).
        minimum_joints: the joints the chain to the end effector must have
            (the task is a 6-D pose; fewer only for tests of the parser).
    Returns:
        The parsed model (cached per distinct section).
    Raises:
        ScenarioError: naming the field, for everything the model makes wrong.
    """
    return _resolve_cached(yaml_dump_typed(config), int(minimum_joints))


@functools.lru_cache(maxsize=16)
def _resolve_cached(config_yaml: str, minimum_joints: int) -> RobotModel:
    config = yaml_load_typed(schema=sc.RobotConfig, data=config_yaml, allow_schema_with_no_yaml=True)
    url = config.model
    plant, instance, _builder = _parsed_plant(config, minimum_joints)
    ee = plant.GetFrameByName(config.end_effector_frame, instance)
    try:
        structure, lengths = chain_from_plant(plant, ee, config.tool_offset)
    except ChainError as e:
        raise sc.ScenarioError(f"robot.model: {e}") from None
    joints = [plant.GetJointByName(name, instance) for name in structure.joint_names]
    if plant.num_positions() != len(joints) or plant.num_actuators() != len(joints):
        raise sc.ScenarioError(
            f"robot.model: {url} has {plant.num_positions()} positions and {plant.num_actuators()} actuators "
            f"but {len(joints)} revolute joints lead to {config.end_effector_frame!r}; the controller needs an "
            f"actuated serial arm (remove or lock the other joints, e.g. a gripper's)")
    assert all(isinstance(j, RevoluteJoint) for j in joints)
    n = len(joints)
    lower = np.array([j.position_lower_limit() for j in joints])
    upper = np.array([j.position_upper_limit() for j in joints])
    effort = np.array([plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()])
    if config.initial_positions is None and url != sc.PUMA560_URL:
        raise sc.ScenarioError(f"robot.initial_positions: give the start angles (rad) of the {n} joints "
                               f"({', '.join(structure.joint_names)}); only the PUMA 560 has a default")
    theta0 = sc.vector("robot.initial_positions", PUMA_INITIAL_POSITIONS if config.initial_positions is None
                       else config.initial_positions, n)
    for i in range(n):
        if not lower[i] - 1e-9 <= theta0[i] <= upper[i] + 1e-9:
            raise sc.ScenarioError(f"robot.initial_positions[{i}]: {theta0[i]} rad is outside joint "
                                   f"{structure.joint_names[i]!r}'s range [{lower[i]}, {upper[i]}]")
    check_mass_matrix(plant, instance, config, theta0)
    all_names = [term_name(structure, k) for k in range(lengths.size)]
    uncertain, dropped_names = _uncertain_entries(config.kinematic_parameters, structure, lengths, all_names)
    names = tuple(all_names[k] for k in uncertain)
    paper_set = url == sc.PUMA560_URL and names == PUMA_DH_NAMES[0]  # the paper's a2, a3, d3, d4
    phi0, lo, hi = _estimate_and_box(config.kinematic_parameters, lengths[uncertain],
                                     [all_names[k] for k in uncertain], PUMA_SECTION_V_ESTIMATE if paper_set else None)
    pos, neg = _coulomb_levels(config, n)
    if config.torque_limits:
        values = np.asarray(config.torque_limit_values, dtype=float)
        if values.size and values.size != n:
            raise sc.ScenarioError(f"robot.torque_limit_values: expected {n} entries (one per joint), got {values.size}")
        if not values.size and not np.all(np.isfinite(effort)):
            raise sc.ScenarioError(f"robot.torque_limit_values: {url} gives no effort limit for every joint; "
                                   f"give the limits")
    # The controller's model: the structure and the known translations; the
    # uncertain entries are zero here and phi_hat in every evaluation.
    controller_lengths = lengths.copy()
    controller_lengths[uncertain] = 0.0
    return RobotModel(
        config=config, url=url, joint_names=structure.joint_names, joint_lower=lower, joint_upper=upper,
        effort_limits=effort, chain=SerialChain(structure, controller_lengths, uncertain,
                                                names=[all_names[k] for k in uncertain]),
        true_lengths=lengths,
        parameter_names=tuple(all_names[k] for k in uncertain), initial_estimate=phi0, lower=lo, upper=hi,
        coulomb_positive=pos, coulomb_negative=neg, initial_positions=theta0,
        disturbance_scale=float(config.disturbance_scale if config.disturbance_scale is not None
                                else 1.0 if url == sc.PUMA560_URL else 0.0),
        dropped_parameters=dropped_names)


def _parsed_plant(config, minimum_joints):
    """The model parsed into a finalized plant: its end-effector frame, the
    length of its chain and its inertias checked.  The plant is registered
    with a SceneGraph, as the station's is, so that a file whose geometry the
    station cannot take (a material defined twice) is refused here."""
    builder = DiagramBuilder()  # owns the plant: returned with it, kept while the plant is used
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
    instance = parse_model(plant, config.model, config, keep_effort_limits=True)
    names = [plant.get_frame(i).name() for i in plant.GetFrameIndices(instance)]
    if config.end_effector_frame not in names:
        close = difflib.get_close_matches(config.end_effector_frame, names, n=3)
        raise sc.ScenarioError(f"robot.end_effector_frame: {config.end_effector_frame!r} is not a frame of "
                               f"{config.model}" + (f"; did you mean {', '.join(map(repr, close))}?" if close else ""))
    check_chain_length(plant, instance, config, minimum_joints)
    check_inertias(plant, instance, config)
    plant.Finalize()
    return plant, instance, builder


def _uncertain_entries(kp, structure, lengths, all_names):
    """The chain indices of the uncertain translations (the user's, checked
    for identifiability, or a base set of the non-zero ones) and the names
    of the entries dropped as unidentifiable."""
    if not kp.uncertain:
        candidates = np.flatnonzero(np.abs(lengths) > 1e-9)
        kept, dropped = base_parameters(structure, candidates)
        return kept, tuple(all_names[k] for k in dropped)
    index = []
    for i, name in enumerate(kp.uncertain):
        if name not in all_names:
            close = difflib.get_close_matches(name, all_names, n=3)
            raise sc.ScenarioError(f"robot.kinematic_parameters.uncertain[{i}]: {name!r} is not a translation "
                                   f"entry of the chain" + (f"; did you mean {', '.join(map(repr, close))}?"
                                                            if close else f"; entries: {', '.join(all_names)}"))
        index.append(all_names.index(name))
    _, dropped = base_parameters(structure, index)
    if dropped.size:
        raise sc.ScenarioError(
            "robot.kinematic_parameters.uncertain: "
            f"{', '.join(all_names[k] for k in dropped)} cannot be told apart from the others by any "
            f"measured position (a joint's origin sliding along its own axis); leave them out")
    return np.asarray(index, dtype=np.int64), ()  # the user's order


def _estimate_and_box(kp, true_phi, names, defaults=None):
    """``phi_hat(0)`` and its box: as given, the arm's ``defaults`` (initial,
    lower, upper) where left out, or derived from the model's values
    (``initial_error``, ``bound_factors``) where empty or without defaults;
    condition (27) checked."""
    m = true_phi.size
    prefix = "robot.kinematic_parameters"
    given = (kp.initial_estimate, kp.lower, kp.upper)
    phi0, lo, hi = (np.asarray(v if v is not None else defaults[i] if defaults is not None else [], dtype=float)
                    for i, v in enumerate(given))
    with np.errstate(over="ignore"):  # a product past the float range is inf: refused by check_box below
        if phi0.size == 0:
            phi0 = (1.0 - kp.initial_error) * true_phi
        if lo.size == 0 and hi.size == 0:
            a, b = kp.bound_factors[0] * true_phi, kp.bound_factors[1] * true_phi
            lo, hi = np.minimum(a, b), np.maximum(a, b)
    for key, values in (("initial_estimate", phi0), ("lower", lo), ("upper", hi)):
        if values.size != m:
            raise sc.ScenarioError(f"{prefix}.{key}: expected {m} entries, one per uncertain parameter "
                                   f"({', '.join(names)}), got {values.size}")
    sc.check_box(prefix, phi0, lo, hi)
    return phi0, lo, hi


def _coulomb_levels(config, n):
    """The link-side Coulomb levels: given, the model's known table, or none."""
    known = KNOWN_FRICTION.get(config.model)
    pos, neg = (np.asarray(v, dtype=float) for v in (config.coulomb_positive, config.coulomb_negative))
    if pos.size == 0:
        pos, neg = known() if known is not None else (np.zeros(n), np.zeros(n))
    for key, values in (("coulomb_positive", pos), ("coulomb_negative", neg)):
        if values.size != n:
            raise sc.ScenarioError(f"robot.{key}: expected {n} entries (one per joint), got {values.size}")
    return pos, neg


def is_puma560(model: RobotModel) -> bool:
    """Whether the model is the project's PUMA 560."""
    return model.url == sc.PUMA560_URL
