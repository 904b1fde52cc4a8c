"""The paper's controller: MPPI on J = J_g + alpha J_o + J_c + beta J_e driven by an online GPIS.

Per control step (``observe`` then ``command``):

1. observe X_t+1, predict X^_t+1 = f(X_t, u_t) with the nominal dynamics;
2. dynamics labels (eqs. 2-3) per component, cleaned by visual labels when a camera is given;
3. GPIS update: add data, refit the kernel hyperparameters, refactor;
4. obstacle set O (training points with mu + Z sigma <= 0) and its gradients, once;
5. every T_e steps choose s = the component with the lowest posterior mean at X_t+1;
6. MPPI (pytorch_mppi) plans from X_t+1; the first control is executed, replanning every step.

Methods differ only by :class:`CostConfig` switches: ``gpis`` (all terms, upper bounds),
``gpis-no-uncertainty`` (no J_e, the upper bound replaced by the mean), ``mppi`` (goal cost only,
no GPIS learning).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import torch

from online_gpis.control.base import Controller
from online_gpis.control.costs import (
    CostConfig,
    collision_cost,
    component_trajectories,
    exploration_cost,
    goal_cost,
    obstacle_cost,
)
from online_gpis.control.mppi import MPPIConfig, make_mppi
from online_gpis.control.settings import ControlBinding, ControlSettings
from online_gpis.gpis.labels import VisualLabeller, clean_labels, dynamics_labels
from online_gpis.gpis.model import GPIS
from online_gpis.gpis.prior import VoxelGridPrior
from online_gpis.perception import Frame


class GPISMPPIController(Controller):
    """MPPI with the GPIS obstacle model (any robot: tasks provide f and the component map).

    Args:
        dynamics: nominal f: (B, nx), (B, nu) -> (B, nx), batched, in MPPI's dtype.
        components: (..., nx) -> (..., n, 3), the state components used by the GPIS.
        goals: (g, 3) goal positions; goal_idx: (g,) their components.
        gpis: a fresh :class:`GPIS` (the controller seeds it with the goals on reset).
        mppi_cfg, cost_cfg: configs.
        visual: optional visual labeller (camera + depth image + point cloud).
        nx: state size.
    """

    def __init__(
        self,
        dynamics: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        components: Callable[[torch.Tensor], torch.Tensor],
        goals: torch.Tensor,
        goal_idx: torch.Tensor,
        gpis: GPIS,
        nx: int,
        mppi_cfg: MPPIConfig | None = None,
        cost_cfg: CostConfig | None = None,
        visual: VisualLabeller | None = None,
        device: torch.device | str = "cpu",
    ) -> None:
        super().__init__()
        self.mppi_cfg = mppi_cfg or MPPIConfig()
        self.cost_cfg = cost_cfg or CostConfig()
        self.device = torch.device(device)
        self.dtype = self.mppi_cfg.torch_dtype
        self.nx, self.nu = nx, self.mppi_cfg.nu
        self.f = dynamics
        self.components = components
        self.goals = torch.as_tensor(goals, dtype=self.dtype, device=self.device).reshape(-1, 3)
        self.goal_idx = torch.as_tensor(goal_idx, dtype=torch.long, device=self.device).reshape(-1)
        if self.goals.shape[0] != self.goal_idx.shape[0]:
            raise ValueError(
                f"{self.goals.shape[0]} goals but {self.goal_idx.shape[0]} goal component indices"
            )
        if not torch.isfinite(self.goals).all():
            raise ValueError("goals contain NaN or infinite values")
        self.gpis = gpis
        self.visual = visual
        self.mppi = make_mppi(self.mppi_cfg, nx, self._dynamics, self._trajectory_cost, self.device)
        self._obstacles: tuple[torch.Tensor, torch.Tensor] | None = None
        self._s = 0
        self._t = 0
        self._x0: torch.Tensor | None = None
        self.last_terms: dict[str, float] = {}
        #: per-command time split (s): nominal rollouts, GPIS queries of the cost, eq. 5, all costs
        self._timers = dict.fromkeys(("rollout_s", "gpis_query_s", "obstacle_cost_s", "cost_s"), 0.0)

    # ------------------------------------------------------------------ MPPI callbacks

    def _dynamics(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        t0 = time.perf_counter()
        out = self.f(x, u)
        self._timers["rollout_s"] += time.perf_counter() - t0
        return out

    def _trajectory_cost(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """states (M, K, T, nx) -> cost (M, K)."""
        t_start = time.perf_counter()
        m, k = states.shape[:2]
        traj = component_trajectories(self._x0, states, self.components)  # (MK, T+1, n, 3)
        cc = self.cost_cfg
        j_g = goal_cost(traj, self.goals, self.goal_idx, cc.r_g, cc.eta)
        total = j_g
        terms = {"J_g": j_g}
        if cc.use_gpis and len(self.gpis) > 0:
            roll = traj[:, 1:]  # (MK, T, n, 3)
            if cc.use_uncertainty:
                explore = cc.beta > 0
                if explore and roll.shape[2] == 1:
                    # one component: its exact variance serves both J_e and the bound
                    post_s = self.gpis.posterior(roll[:, :, 0], var=cc.exploration_var)
                    score = post_s.upper.unsqueeze(-1)
                else:
                    score = self.gpis.posterior(roll, var="screen").upper
                    if explore:
                        post_s = self.gpis.posterior(roll[:, :, self._s], var=cc.exploration_var)
                if explore:
                    j_e = exploration_cost(post_s.var)
                    total = total + cc.beta * j_e
                    terms["J_e"] = j_e
            else:
                # the ablation: the mean's sign decides. With a float32 mean (the rope) the
                # screened call recomputes in float64 every row whose mean could be <= 0, so the
                # J_c set is the float64 one (the other rows' means are float32, never decisive)
                mode = "screen" if self.gpis.cfg.mean_precision == "float32" else "none"
                score = self.gpis.posterior(roll, var=mode).mean
            j_c = collision_cost(score, cc.c)
            t_q = time.perf_counter()
            self._timers["gpis_query_s"] += t_q - t_start
            o, og = self._obstacles if self._obstacles is not None else self._obstacle_set()
            j_o = obstacle_cost(
                traj, o.to(traj.dtype), og.to(traj.dtype), compiled=cc.obstacle_kernel == "compiled"
            )
            self._timers["obstacle_cost_s"] += time.perf_counter() - t_q
            total = total + cc.alpha * j_o + j_c
            terms.update(J_c=j_c, J_o=j_o)
        self._last_terms_batch = terms
        self._timers["cost_s"] += time.perf_counter() - t_start
        return total.reshape(m, k)

    # ------------------------------------------------------------------ contract

    def _obstacle_set(self) -> tuple[torch.Tensor, torch.Tensor]:
        self._obstacles = self.gpis.obstacle_set(use_uncertainty=self.cost_cfg.use_uncertainty)
        return self._obstacles

    def reset(self, state: torch.Tensor) -> None:
        state = self.check_state(state, self.nx)
        self.mppi.reset()
        self._t = 0
        self._s = 0
        self._obstacles = None
        if self.cost_cfg.use_gpis and len(self.gpis) == 0:
            self.gpis.seed_goals(self.goals.to(torch.float64))
            self.gpis.factorize()

    def observe(
        self, state: torch.Tensor, action: torch.Tensor, next_state: torch.Tensor, frame: Frame | None = None
    ) -> None:
        state = self.check_state(state, self.nx)
        next_state = self.check_state(next_state, self.nx, "next_state")
        action = self.check_state(action, self.nu, "action")
        self._t += 1
        if not self.cost_cfg.use_gpis:
            return
        t0 = time.perf_counter()
        with torch.no_grad():
            x = state.to(self.device, self.dtype).unsqueeze(0)
            u = action.to(self.device, self.dtype).unsqueeze(0)
            pred = self.f(x, u)[0]
        comp = self.components(torch.stack([state.to(pred), next_state.to(pred), pred]))
        labels = dynamics_labels(
            comp[0], comp[1], comp[2], self.gpis.cfg.gamma, self.gpis.cfg.delta,
            self.gpis.cfg.min_pred_disp, self.gpis.cfg.label_ratio,
        )
        if self.visual is not None:
            vis = self.visual(comp[1].double().cpu().numpy(), frame)
            labels = clean_labels(labels, vis)
            self.diagnostics.update(n_visible=int(vis.visible.sum()), n_contact=int(vis.contact.sum()))
        pts, lab = labels.points_and_labels()
        t1 = time.perf_counter()
        self.gpis.update(pts, lab)
        self._obstacles = None
        t2 = time.perf_counter()
        self.diagnostics.update(
            label_s=t1 - t0,
            gpis_update_s=t2 - t1,
            gpis_size=len(self.gpis),
            lengthscale=self.gpis.lengthscale,
            outputscale=self.gpis.outputscale,
            noise=self.gpis.noise,
            min_label=float(lab.min()),
        )

    def command(self, state: torch.Tensor) -> torch.Tensor:
        state = self.check_state(state, self.nx)
        t0 = time.perf_counter()
        for key in self._timers:
            self._timers[key] = 0.0
        x = state.to(self.device, self.dtype)
        self._x0 = x.reshape(1, 1, 1, self.nx)
        cc = self.cost_cfg
        if cc.use_gpis and len(self.gpis) > 0:
            self._obstacle_set()
            if cc.use_uncertainty and (self._t - 1) % cc.t_e == 0:
                comp = self.components(x.unsqueeze(0))[0]  # (n, 3)
                # one component (the peg): s = 0 always, no query needed
                self._s = int(torch.argmin(self.gpis.posterior(comp).mean)) if comp.shape[0] > 1 else 0
        with torch.no_grad():
            u = self.mppi.command(x)
        terms = {
            k: float((v * self.mppi.omega).sum()) for k, v in self._last_terms_batch.items()
        }
        self.last_terms = terms
        self.diagnostics.update(
            plan_s=time.perf_counter() - t0,
            **self._timers,
            n_obstacles=0 if self._obstacles is None else int(self._obstacles[0].shape[0]),
            component_s=self._s,
            **{f"cost_{k}": v for k, v in terms.items()},
        )
        return u.detach()

    def last_rollouts(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None:
        """Read only, for plots and recordings: the last plan's sampled rollouts (K, T, nx), their
        costs (K,) and the nominal control sequence U (T, nu) as MPPI holds it after ``command``;
        ``None`` before the first plan."""
        states, cost = getattr(self.mppi, "states", None), getattr(self.mppi, "cost_total", None)
        if states is None or cost is None:
            return None
        k_t_nx = states.reshape(-1, *states.shape[-2:])  # (M, K, T, nx) -> (M K, T, nx), M = 1
        return k_t_nx.detach(), cost.reshape(-1).detach(), self.mppi.U.detach()


def make_gpis_mppi(cfg: ControlSettings, binding: ControlBinding) -> GPISMPPIController:
    """The controller of the GPIS methods (and plain MPPI) for a run config and a bound task.

    Uses ``cfg.gpis``, ``cfg.mppi``, ``cfg.cost`` and ``cfg.device``; from the binding the nominal
    dynamics, the component map, the goal components and, where the task has a camera, its
    depth image D and point cloud P: visual labels (``cfg.gpis.visual_labels``) and, with
    ``cfg.gpis.prior == "voxel"``, the voxel-grid prior mean built from P.
    """
    gcfg = cfg.gpis
    prior = None
    if gcfg.prior == "voxel":
        if binding.scene_cloud is None:
            raise ValueError(
                f"gpis.prior=voxel needs the task's point cloud of the scene, and task {cfg.task!r} "
                "has no camera (use gpis.prior=constant)"
            )
        prior = VoxelGridPrior.from_point_cloud(
            binding.scene_cloud, gcfg.voxel_size, bounds=binding.voxel_bounds,
            occupied_value=gcfg.voxel_occupied_value, free_value=gcfg.voxel_free_value,
        )
    visual = None
    if binding.camera is not None and gcfg.visual_labels and cfg.cost.use_gpis:
        visual = VisualLabeller(
            binding.camera, binding.scene_depth, binding.scene_cloud, gcfg.r_c,
            visibility=gcfg.visibility,
            contact_offset=gcfg.component_radius if gcfg.contact_from == "surface" else 0.0,
        )
    return GPISMPPIController(
        binding.dynamics,
        binding.components,
        binding.goals(),
        binding.goal_idx,
        GPIS(gcfg, prior=prior, device=cfg.device),
        nx=binding.nx,
        mppi_cfg=cfg.mppi,
        cost_cfg=cfg.cost,
        visual=visual,
        device=cfg.device,
    )
