"""End-effector pose sensor: the only path by which the true kinematics
reach the controller (think of a camera measuring the tool)."""

import numpy as np
from pydrake.systems.framework import LeafSystem

from .quaternion import canonical


class EndEffectorPoseSensor(LeafSystem):
    """Reads the end-effector body's pose in the world (= task) frame from the
    plant's ``body_poses`` output.

    Input: ``body_poses`` (abstract, from MultibodyPlant).
    Outputs: ``p`` (3) and ``q`` (4, wxyz, ``w >= 0``) of the measured pose,
    and ``pose`` = ``[p; q]`` (7)."""

    def __init__(self, plant, body):
        super().__init__()
        self._index = int(body.index())
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", plant.get_body_poses_output_port().Allocate())
        # [p; q] once per change of the plant's poses, into the (cached) pose
        # port; p and q are slices of it.
        deps = {self._poses.ticket()}
        self._pose = self.DeclareVectorOutputPort("pose", 7, self._calc_pose, prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("p", 3, self._make_calc(slice(0, 3)), prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("q", 4, self._make_calc(slice(3, 7)), prerequisites_of_calc=deps)

    def _calc_pose(self, context, output):
        X = self._poses.Eval(context)[self._index]
        output.SetFromVector(np.concatenate([X.translation(), canonical(X.rotation().ToQuaternion().wxyz())]))

    def _make_calc(self, part):
        def calc(context, output):
            output.SetFromVector(self._pose.Eval(context)[part])
        return calc
