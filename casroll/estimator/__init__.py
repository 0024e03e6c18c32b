"""State estimation from a robot's sensing: an EKF on casroll's rolling model
(:mod:`casroll.estimator.ekf`) and a Kalman filter of the model's error about the object
-- the wrench a wrong mass and a push put on it (:mod:`casroll.estimator.model_error`)."""
