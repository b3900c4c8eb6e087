"""Baseline: task-space computed torque with the exact model and kinematics
(what knowing everything buys)."""

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces
from pydrake.systems.framework import LeafSystem

from .. import puma560
from ..joint_forces import coulomb_friction
from ..quaternion import orientation_error, rotation_from_wxyz
from ..trajectory import REFERENCE_LAYOUT



def controller_model() -> MultibodyPlant:
    """The controller's own plant: the nominal PUMA 560 (true kinematics and
    rigid-body dynamics, rotor inertia and viscous damping; no payload)."""
    return puma560.make_plant()


class TaskSpaceComputedTorque(LeafSystem):
    """``tau = ID(theta, thd, thdd_cmd)`` (Drake's inverse dynamics with gravity
    and joint damping) where ``J thdd_cmd + Jdot thd = a`` and

        a = [pd_ddot + Kd_p (pd_dot - p_dot) + Kp_p ep;
             wd_dot  + Kd_w (wd - w)       - 2 Kp_w Rd ev]

    with ``ep = pd - p``, ``eq = [eo, ev] = quat(Rd^T R)`` from the sensor
    and ``[p_dot; w] = J thd``, plus the simulated Coulomb friction: the
    exact model is everything but the external disturbance ``tau_ed`` (and
    a payload, when a scenario adds one).  Inputs: ``plant_state``, ``p``, ``q`` and the
    trajectory ports.  Outputs: ``tau``."""

    def __init__(self, Kp, Kd, friction=None):
        super().__init__()
        # Exact model includes the simulated Coulomb friction (a callable
        # thd -> friction torque), but not the external disturbance tau_ed.
        self._friction = friction
        self._model = controller_model()
        self._model_context = self._model.CreateDefaultContext()
        self._frame = self._model.GetBodyByName(puma560.EE_LINK).body_frame()
        self._world = self._model.world_frame()
        self._forces = MultibodyForces(self._model)
        self._Kp = np.asarray(Kp, dtype=float)
        self._Kd = np.asarray(Kd, dtype=float)
        n = self._model.num_velocities()
        self._n = n
        self._state = self.DeclareVectorInputPort("plant_state", 2 * n)
        self._p = self.DeclareVectorInputPort("p", 3)
        self._q = self.DeclareVectorInputPort("q", 4)
        self._traj = {name: self.DeclareVectorInputPort(name, size) for name, size in REFERENCE_LAYOUT}
        self.DeclareVectorOutputPort("tau", n, self._calc_tau,
                                     prerequisites_of_calc={self.all_input_ports_ticket()})

    def _calc_tau(self, context, output):
        x = self._state.Eval(context)
        n = self._n
        m, mc = self._model, self._model_context
        m.SetPositionsAndVelocities(mc, x)
        J = m.CalcJacobianSpatialVelocity(mc, JacobianWrtVariable.kV, self._frame, np.zeros(3),
                                          self._world, self._world)
        J = np.vstack([J[3:], J[:3]])  # [Jp; Jw]
        bias = m.CalcBiasSpatialAcceleration(mc, JacobianWrtVariable.kV, self._frame, np.zeros(3),
                                             self._world, self._world)
        Jdot_v = np.concatenate([bias.translational(), bias.rotational()])
        v = J @ x[n:]
        t = {name: port.Eval(context) for name, port in self._traj.items()}
        ep = t["pd"] - self._p.Eval(context)
        Rd = rotation_from_wxyz(t["qd"])
        ev = orientation_error(Rd, rotation_from_wxyz(self._q.Eval(context)))[1:]
        Kp, Kd = self._Kp, self._Kd
        a = np.concatenate([
            t["pd_ddot"] + Kd[:3] * (t["pd_dot"] - v[:3]) + Kp[:3] * ep,
            t["wd_dot"] + Kd[3:] * (t["wd"] - v[3:]) - 2.0 * Kp[3:] * (Rd @ ev),
        ])
        thdd = np.linalg.solve(J, a - Jdot_v)
        m.CalcForceElementsContribution(mc, self._forces)  # gravity and joint damping
        tau = m.CalcInverseDynamics(mc, thdd, self._forces)
        if self._friction is not None:
            tau = tau + self._friction(x[n:])
        output.SetFromVector(tau)


def add_computed_torque_controller(plug):
    s = plug.scenario
    cfg = s.baselines.computed_torque
    positive, negative = puma560.coulomb_link_side()
    scale, v = s.plant.friction_scale, s.plant.friction_smoothing_velocity

    def friction(thd):
        return coulomb_friction(thd, scale * positive, scale * negative, v)

    ct = plug.builder.AddNamedSystem("computed_torque", TaskSpaceComputedTorque(cfg.Kp, cfg.Kd, friction))
    plug.connect_measurements(ct)
    return {"tau": ct.GetOutputPort("tau")}
