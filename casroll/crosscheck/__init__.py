"""An independent check of casroll in MuJoCo (optional extra ``casroll[mujoco]``)."""
