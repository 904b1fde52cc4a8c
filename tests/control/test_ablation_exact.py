"""The ablation's J_c set with a float32 mean (the rope's speed path) equals the float64 one."""

from dataclasses import replace

import torch

from online_gpis.gpis.model import GPIS, GPISConfig
from online_gpis.gpis.synthetic import make_rope_problem


def test_ablation_sign_of_the_mean_is_exact_with_float32():
    p = make_rope_problem(n_train=600, k=40, t=10, n=25, seed=1)
    base = GPISConfig(nu=0.5, zeta=0.75, prior="voxel", d_max=3000)
    fast = replace(base, mean_precision="float32", screen="bounds", local_points=64)
    exact, approx = GPIS(base, prior=p["prior"]), GPIS(fast, prior=p["prior"])
    for g in (exact, approx):
        g.add(p["x"], p["y"])
        g.set_hyperparameters(0.05, 0.5, 1e-3)
    roll = p["traj"][:, 1:]
    m64 = exact.posterior(roll).mean
    post = approx.posterior(roll, var="screen")
    m_screen = post.mean
    assert (m64 <= 0).any() and (m64 > 0).any()  # both sides present
    assert torch.equal(m64 <= 0, m_screen <= 0)
    # rows recomputed in float64: all whose sign the float32 bound leaves open (the others'
    # signs are proven, e.g. mu + Z sigma_max <= 0 fires whatever the variance)
    f64 = post.mean_err == 0
    open_sign = (m64.abs() <= post.mean_err.clamp_min(0)) | f64
    assert open_sign.any()
    assert (m64[f64] - m_screen[f64]).abs().max() <= 1e-6
    assert ((m64 - m_screen).abs() <= post.mean_err + 1e-12).all()  # elsewhere within its bound
