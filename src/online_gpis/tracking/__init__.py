"""State estimation between the env and the controller: the estimator slot and its registry."""

from online_gpis.tracking.base import ESTIMATORS, StateEstimator, TrueState, make_estimator

__all__ = ["ESTIMATORS", "StateEstimator", "TrueState", "make_estimator"]
