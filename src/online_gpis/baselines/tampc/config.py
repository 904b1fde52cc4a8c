"""TAMPC's parameters (:class:`TAMPCConfig`) and its modes."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from online_gpis.config import check

Mode = Literal["nominal", "local", "recovery"]
MODES: tuple[str, ...] = ("nominal", "local", "recovery")


@dataclass(frozen=True)
class TAMPCConfig:
    """TAMPC parameters; defaults are the peg's (docs/tampc.md).

    Per-task values are set in the settings table (:mod:`online_gpis.settings`): ``speed_window``
    15 for Peg-U (5 otherwise), ``trap_weight_decay`` 0.95 for Peg-I (0.9 otherwise), ``goal_q``
    sized to the state.
    """

    # --- mode switching
    #: local mode when ||(X_t - f(X_t-1, u_t-1)) / E|| exceeds this
    error_threshold: float = 12.3
    #: E per state dimension (state units) where the dynamics exposes no ``mean_abs_error``
    default_error_scale: float = 1e-3
    #: ||u|| at or below this is a zero-effort step: it neither triggers local mode nor counts
    #: as recognised (controls are in [-1, 1]^nu)
    min_effort: float = 0.1
    #: consecutive recognised steps that end local mode
    leave_local_steps: int = 3
    # --- online GP on f's error (local and recovery modes)
    #: False: no online error model (the rope); local mode then plans with f alone, M = 1
    use_gp: bool = True
    gp_window: int = 50
    gp_steps: int = 15
    gp_lr: float = 0.1
    #: floor of the per-dimension input standardisation scale (inputs are (X, u))
    gp_input_floor: float = 1e-3
    #: M: rollouts per control sequence while the GP is used
    rollout_samples: int = 10
    # --- trap detection
    #: v_nom and the stuck test use average planar speeds over windows of this many steps
    speed_window: int = 5
    stuck_factor: float = 0.6
    #: state indices of the planar position used for speeds and distances
    distance_idx: tuple[int, ...] = (0, 1)
    # --- trap cost
    trap_weight_init: float = 1.0
    #: per nominal step
    trap_weight_decay: float = 0.9
    #: cap of 1/d^2 (1/m^2)
    trap_cost_cap: float = 1e5
    #: "exact": w = goal / unit trap cost at the last nominal states on leaving recovery;
    #: "original": that divided once more by the old w (the original code's quirk, kept by
    #: default: see docs/tampc.md)
    trap_renorm: Literal["exact", "original"] = "original"
    #: where the trap cost's distance d is measured: "pre" (ours, the default so far: from the
    #: state the action is applied at) or "post" (the setup's: from the predicted state after it)
    trap_distance: Literal["pre", "post"] = "pre"
    # --- recovery
    recovery_horizon: int = 5
    #: recognised steps that end recovery
    recovery_exit_steps: int = 3
    recovery_max_steps: int = 20
    #: "slow" for the moved-away exit: recent average speed below this times v_nom
    recovery_slow_factor: float = 0.1
    #: cost (a): the last this many nominal states; cost (b): this many largest-move states
    n_nominal_targets: int = 5
    n_free_targets: int = 4
    #: also charge the trap cost in recovery (not part of TAMPC's recovery costs; off by default)
    recovery_trap_cost: bool = False
    #: "none": the recovery costs as they are (squared distances, ~1e-3 m^2, near MPPI's lambda);
    #: "step": each divided by (recovery_horizon + terminal_weight) v_nom^2, so that a plan one
    #: nominal step nearer its targets at every step costs ~1 less (an option of ours, docs/tampc.md)
    recovery_cost_scale: Literal["none", "step"] = "none"
    # --- bandit over the blend of the two recovery costs
    bandit_arms: int = 100
    thompson_every: int = 3
    bandit_obs_noise: float = 0.3
    bandit_process_noise: float = 0.1
    # --- goal cost (X - g)^T Q (X - g) + u^T R u, terminal weight x the state part
    goal_q: tuple[float, ...] = (1.0, 1.0, 0.0, 0.0, 0.0)
    control_r: float = 0.01
    terminal_weight: float = 50.0
    #: the terminal term weights the whole last-step goal cost, u^T R u included (the setup's);
    #: False: the state part only (ours, the default so far)
    terminal_control: bool = False

    def __post_init__(self) -> None:
        check(self.error_threshold > 0, f"error_threshold must be > 0, got {self.error_threshold}")
        check(self.default_error_scale > 0, "default_error_scale must be > 0")
        check(self.min_effort >= 0, f"min_effort must be >= 0, got {self.min_effort}")
        for name in ("leave_local_steps", "gp_window", "rollout_samples", "speed_window",
                     "recovery_horizon", "recovery_exit_steps", "recovery_max_steps",
                     "n_nominal_targets", "n_free_targets", "thompson_every"):
            check(getattr(self, name) >= 1, f"{name} must be >= 1, got {getattr(self, name)}")
        check(self.gp_steps >= 0, f"gp_steps must be >= 0, got {self.gp_steps}")
        check(self.gp_lr > 0, f"gp_lr must be > 0, got {self.gp_lr}")
        check(self.gp_input_floor > 0, "gp_input_floor must be > 0")
        check(0 < self.stuck_factor < 1, f"stuck_factor must be in (0, 1), got {self.stuck_factor}")
        check(len(self.distance_idx) >= 1, "distance_idx needs at least one state index")
        check(all(i >= 0 for i in self.distance_idx), f"distance_idx must be >= 0: {self.distance_idx}")
        check(len(set(self.distance_idx)) == len(self.distance_idx), "distance_idx has repeats")
        check(self.trap_weight_init > 0, "trap_weight_init must be > 0")
        check(0 < self.trap_weight_decay <= 1, "trap_weight_decay must be in (0, 1]")
        check(self.trap_cost_cap > 0, f"trap_cost_cap must be > 0, got {self.trap_cost_cap}")
        check(self.trap_renorm in ("exact", "original"), f"trap_renorm: {self.trap_renorm!r}")
        check(self.trap_distance in ("pre", "post"), f"trap_distance: {self.trap_distance!r}")
        check(
            self.recovery_cost_scale in ("none", "step"),
            f"recovery_cost_scale must be 'none' or 'step': {self.recovery_cost_scale!r}",
        )
        check(0 <= self.recovery_slow_factor < 1, "recovery_slow_factor must be in [0, 1)")
        check(self.bandit_arms >= 2, f"bandit_arms must be >= 2, got {self.bandit_arms}")
        check(self.bandit_obs_noise > 0, "bandit_obs_noise must be > 0")
        check(self.bandit_process_noise >= 0, "bandit_process_noise must be >= 0")
        check(len(self.goal_q) >= 1 and all(q >= 0 for q in self.goal_q), "goal_q must be >= 0")
        check(self.control_r >= 0, f"control_r must be >= 0, got {self.control_r}")
        check(self.terminal_weight >= 0, f"terminal_weight must be >= 0: {self.terminal_weight}")
