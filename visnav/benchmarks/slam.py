"""Particle-filter SLAM benchmarks: one filter step, vectorised against a per-particle loop.

A step is ``predict(u)`` + ``update(z, ids)`` with 50 landmarks observed (all already in
the map, so every observation is an EKF update) + systematic resampling (forced every
step with ``resample_threshold=1``). The baseline, :func:`loop_step`, is the same
algorithm written the straightforward way, one particle and one observation at a time
(the shape of most textbook FastSLAM code); it draws the same random numbers in the same
order, so from the same state it produces the same particles (the tests check this).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from visnav import slam
from visnav.bench import Case

N_LANDMARKS = 50


@dataclass
class LoopParticle:
    """One particle of the loop baseline: its own pose, landmark arrays and log weight."""

    pose: np.ndarray
    means: np.ndarray
    covs: np.ndarray
    seen: np.ndarray
    log_weight: float


def particles_from(f: slam.FastSLAM) -> list[LoopParticle]:
    """Copy a :class:`visnav.slam.FastSLAM` state into a list of loop particles."""
    return [
        LoopParticle(f.poses[k].copy(), f.means[k].copy(), f.covs[k].copy(), f.seen[k].copy(),
                     float(f.log_weights[k]))
        for k in range(f.n_particles)
    ]


def loop_step(
    particles: list[LoopParticle],
    u: np.ndarray,
    z: np.ndarray,
    ids: np.ndarray,
    model: slam.RangeBearing,
    motion_std: np.ndarray,
    rng: np.random.Generator,
    new_landmark_log_likelihood: float,
    resample_threshold: float,
) -> list[LoopParticle]:
    """One FastSLAM 1.0 step with known ids, a Python loop per particle and per observation.

    Returns the particle list after resampling (new copies) or the same list.
    """
    P = len(particles)
    R = model.noise_cov
    noise = rng.standard_normal((P, 3)) * motion_std
    for k, p in enumerate(particles):
        p.pose = slam.compose(p.pose, u + noise[k])
    for p in particles:
        for m in range(z.shape[0]):
            j = int(ids[m])
            if p.seen[j]:
                mu, sig = p.means[j], p.covs[j]
                zhat = model.predict(p.pose, mu)
                H = model.jacobian(p.pose, mu)
                S = H @ sig @ H.T + R
                Sinv = np.linalg.inv(S)
                nu = model.residual(z[m], zhat)
                K = sig @ H.T @ Sinv
                IKH = np.eye(2) - K @ H
                p.means[j] = mu + K @ nu
                new_sig = IKH @ sig @ IKH.T + K @ R @ K.T
                p.covs[j] = 0.5 * (new_sig + new_sig.T)
                p.log_weight += float(-0.5 * nu @ Sinv @ nu - 0.5 * np.log(np.linalg.det(S)) - np.log(2 * np.pi))
            else:
                mu = model.inverse(p.pose, z[m])
                Ginv = np.linalg.inv(model.jacobian(p.pose, mu))
                sig = Ginv @ R @ Ginv.T
                p.means[j], p.covs[j], p.seen[j] = mu, 0.5 * (sig + sig.T), True
                p.log_weight += new_landmark_log_likelihood
    lw = np.array([p.log_weight for p in particles])
    lw, _ = slam.normalize_log_weights(lw)
    for p, w in zip(particles, lw):
        p.log_weight = float(w)
    if slam.effective_sample_size(lw) < resample_threshold * P:
        idx = slam.systematic_resample(lw, rng)
        particles = [
            LoopParticle(particles[i].pose.copy(), particles[i].means.copy(), particles[i].covs.copy(),
                         particles[i].seen.copy(), -np.log(P))
            for i in idx
        ]
    return particles


def _setup(n_particles: int, seed: int = 0):
    """A filter whose map already holds ``N_LANDMARKS`` landmarks, and one step's data."""
    rng = np.random.default_rng(seed)
    model = slam.RangeBearing(0.1, 0.02)
    world = rng.uniform(-5.0, 5.0, (N_LANDMARKS, 2))
    z = slam.range_bearing_predict(np.zeros(3), world)
    ids = np.arange(N_LANDMARKS)
    f = slam.FastSLAM(n_particles, N_LANDMARKS, motion_std=(0.02, 0.02, 0.005), model=model,
                      resample_threshold=1.0, rng=seed)
    f.update(z, ids=ids)
    return f, z, ids


def cases(quick: bool = False) -> list[Case]:
    out = []
    for P in ((100,) if quick else (100, 1000)):
        f, z, ids = _setup(P)
        u = np.zeros(3)
        state = {"particles": particles_from(f)}
        loop_rng = np.random.default_rng(1)

        def vectorised(f=f, z=z, ids=ids, u=u):
            f.predict(u)
            f.update(z, ids=ids)

        def loop(f=f, z=z, ids=ids, u=u, state=state, loop_rng=loop_rng):
            state["particles"] = loop_step(state["particles"], u, z, ids, f.model, f.motion_std, loop_rng,
                                           f.new_landmark_log_likelihood, 1.0)

        out.append(Case(
            group="slam",
            name=f"fastslam_step_{P}p_{N_LANDMARKS}lm",
            func=vectorised,
            baseline=loop,
            baseline_name="per-particle Python loop",
        ))
    return out
