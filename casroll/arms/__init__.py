"""Joint-space arms and the named scenes that place them.

* :mod:`~casroll.arms.joint` -- :class:`JointArm`, a PUMA-like 6R arm with closed-form IK;
* :mod:`~casroll.arms.urdf` -- :class:`~casroll.arms.urdf.URDFArm`, any fixed-base URDF chain
  (adam-robotics);
* :mod:`~casroll.arms.urdf_chain` -- reading and validating a URDF chain;
* :mod:`~casroll.arms.panda` -- the Franka Panda (7 joints, a posture output);
* :mod:`~casroll.arms.scenes` -- two arms holding the paper's ball (UR5 pair, Panda + UR5, ...);
* :mod:`~casroll.arms.spec` -- :class:`~casroll.arms.spec.ArmSpec`, an arm of a scene as data
  (the ``[model.arm1]`` / ``[model.arm2]`` tables of a configuration).

The arm interface they implement, :class:`Arm`, and the paper's free effector,
:class:`RigidEffector`, belong to the model (:mod:`casroll.model.effector`) and are
re-exported here.
"""

from casroll.arms.joint import JointArm
from casroll.arms.spec import ArmSpec
from casroll.model.effector import PATH_PITCH_MIN, Arm, ArmLimitError, RigidEffector

__all__ = ["PATH_PITCH_MIN", "Arm", "ArmLimitError", "ArmSpec", "JointArm", "RigidEffector"]
