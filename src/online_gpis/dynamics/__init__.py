"""Learned nominal dynamics models (generic MLP) and the peg's shipped model."""

from online_gpis.dynamics.mlp import MLPConfig, MLPDynamics, TrainConfig, TrainResult, train_mlp
from online_gpis.dynamics.peg import collect_freespace_data, load_peg_dynamics

__all__ = ["MLPConfig", "MLPDynamics", "TrainConfig", "TrainResult", "collect_freespace_data",
           "load_peg_dynamics", "train_mlp"]
