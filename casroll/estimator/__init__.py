"""State estimation from a robot's sensing: an EKF on casroll's rolling model
(:mod:`casroll.estimator.ekf`)."""
