"""MuJoCo as the plant: casroll's law (and estimator) in MuJoCo's closed loop.

:mod:`casroll.mujoco.scene` builds the plant with ``mujoco.MjSpec`` (free effectors, a
free object); :mod:`casroll.mujoco.state` turns MuJoCo's bodies into casroll states;
:mod:`casroll.mujoco.loop` runs the law at the control rate with MuJoCo stepping the
plant and measures each contact's slip, normal force and loss at every step;
:mod:`casroll.mujoco.compare` compares the loop with casroll's own closed loop;
:mod:`casroll.mujoco.robust` runs the robustness scenario of ``casroll mpc`` (its three
controllers, model error, a push, noise) with MuJoCo as the true plant;
:mod:`casroll.mujoco.track` tracks a planner's plan in MuJoCo's loop beside casroll's own
tracked loop (plan -> track); :mod:`casroll.mujoco.global_loop` runs the global
(quaternion) system's law with MuJoCo as the plant, the reorientations by rolling.
"""
