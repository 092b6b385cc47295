"""Particle-filter SLAM benchmarks: one filter step against a per-particle loop and dense arrays.

A step is ``predict(u)`` + ``update(z, ids)`` with 50 landmarks observed (all already in
the map, so every observation is an EKF update) + systematic resampling (forced every
step with ``resample_threshold=1``). The baseline, :func:`loop_step`, is the same
algorithm written the straightforward way, one particle and one observation at a time
(the shape of most textbook FastSLAM code); it draws the same random numbers in the same
order, so from the same state it produces the same particles (the tests check this).

A third case holds a large map (1,000 particles x 5,000 landmarks, 50 observed per step,
forced resampling; target 40 ms per step) beside :func:`dense_step`, the same filter on
dense (P, L) arrays vectorised with numpy, whose resampling copies every map (also
tested to give the same particles). Its row reports the landmark store's memory
(:func:`store_memory`: in use, allocated, growth and blocks copied per step; only blocks
a particle writes after a resample are copied) beside the dense arrays' size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from visnav import se2, slam
from visnav.bench import Case

__all__ = [
    "N_LANDMARKS",
    "LoopParticle",
    "particles_from",
    "loop_step",
    "dense_step",
    "dense_state",
    "big_map",
    "store_memory",
    "cases",
]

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
    means, covs, seen = f.means, f.covs, f.seen  # each property builds a new (P, L, ...) array
    return [
        LoopParticle(f.poses[k].copy(), means[k], covs[k], seen[k], float(f.log_weights[k]))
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
        p.pose = se2.compose_unchecked(p.pose, u + noise[k])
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


def dense_step(state: dict, u: np.ndarray, z: np.ndarray, ids: np.ndarray, model: slam.RangeBearing,
               motion_std: np.ndarray, rng: np.random.Generator, new_landmark_log_likelihood: float,
               resample_threshold: float) -> dict:
    """One FastSLAM 1.0 step with known ids on dense (P, L) arrays, vectorised with numpy.

    The textbook vectorised layout: ``state`` holds ``poses`` (P, 3), ``means`` (P, L, 2),
    ``covs`` (P, L, 2, 2), ``seen`` (P, L) and ``log_weights`` (P,); every observation
    of every particle is one row of a batched EKF (``numpy.linalg.inv`` on the stacked
    2x2 innovation covariances), and resampling copies every particle's whole map by
    fancy indexing. It draws the same random numbers in the same order as
    :class:`visnav.slam.FastSLAM`, so from the same state it gives the same particles.
    Returns the new state.
    """
    P = state["poses"].shape[0]
    R = model.noise_cov
    poses = se2.compose_unchecked(state["poses"], u + rng.standard_normal((P, 3)) * motion_std)
    means, covs, seen = state["means"], state["covs"], state["seen"]
    pidx = np.repeat(np.arange(P), len(ids))
    midx = np.tile(np.arange(len(ids)), P)
    jidx = np.tile(ids, P)
    old = seen[pidx, jidx]
    loglik = np.zeros(P)
    pa, ma, ja = pidx[old], midx[old], jidx[old]
    if pa.size:
        mu, sig, pose = means[pa, ja], covs[pa, ja], poses[pa]
        H = model.jacobian(pose, mu)
        Ht = np.swapaxes(H, -1, -2)
        S = H @ sig @ Ht + R
        Sinv = np.linalg.inv(S)
        K = sig @ Ht @ Sinv
        nu = model.residual(z[ma], model.predict(pose, mu))
        means[pa, ja] = mu + (K @ nu[..., None])[..., 0]
        IKH = np.eye(2) - K @ H
        new = IKH @ sig @ np.swapaxes(IKH, -1, -2) + K @ R @ np.swapaxes(K, -1, -2)
        covs[pa, ja] = 0.5 * (new + np.swapaxes(new, -1, -2))
        d2 = np.einsum("ni,nij,nj->n", nu, Sinv, nu)
        loglik += np.bincount(pa, weights=-0.5 * d2 - 0.5 * np.log(np.linalg.det(S)) - np.log(2 * np.pi),
                              minlength=P)
    pn, mn, jn = pidx[~old], midx[~old], jidx[~old]
    if pn.size:
        mu = model.inverse(poses[pn], z[mn])
        Ginv = np.linalg.inv(model.jacobian(poses[pn], mu))
        sig = Ginv @ R @ np.swapaxes(Ginv, -1, -2)
        means[pn, jn], covs[pn, jn], seen[pn, jn] = mu, 0.5 * (sig + np.swapaxes(sig, -1, -2)), True
        loglik += new_landmark_log_likelihood * np.bincount(pn, minlength=P)
    lw, _ = slam.normalize_log_weights(state["log_weights"] + loglik)
    out = {"poses": poses, "means": means, "covs": covs, "seen": seen, "log_weights": lw}
    if slam.effective_sample_size(lw) < resample_threshold * P:
        idx = slam.systematic_resample(lw, rng)
        out = {k: v[idx] for k, v in out.items()}
        out["log_weights"] = np.full(P, -np.log(P))
    return out


def dense_state(f: slam.FastSLAM) -> dict:
    """A :class:`visnav.slam.FastSLAM`'s state as the dense arrays :func:`dense_step` works on."""
    return {"poses": f.poses.copy(), "means": f.means, "covs": f.covs, "seen": f.seen,
            "log_weights": f.log_weights.copy()}


def big_map(n_particles: int = 1000, n_landmarks: int = 5000, observed: int = 50, seed: int = 0):
    """A filter whose every particle holds ``n_landmarks`` landmarks, and a step function.

    The step observes ``observed`` landmarks drawn afresh each call (ids from a seeded
    generator), as a robot that keeps seeing parts of a large mapped area; returns
    ``(filter, step)`` where ``step()`` runs predict + update + forced resampling.
    """
    rng = np.random.default_rng(seed)
    model = slam.RangeBearing(0.1, 0.02)
    world = rng.uniform(-50.0, 50.0, (n_landmarks, 2))
    f = slam.FastSLAM(n_particles, n_landmarks, motion_std=(0.02, 0.02, 0.005), model=model,
                      resample_threshold=1.0, rng=seed)
    for a in range(0, n_landmarks, 1000):
        ids = np.arange(a, min(a + 1000, n_landmarks))
        f.update(slam.range_bearing_predict(np.zeros(3), world[ids]), ids=ids)
    u = np.zeros(3)

    def step():
        ids = np.sort(rng.choice(n_landmarks, observed, replace=False))
        f.predict(u)
        f.update(slam.range_bearing_predict(np.zeros(3), world[ids]), ids=ids)

    return f, step, world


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
    P, L = (100, 500) if quick else (1000, 5000)
    f, step, world = big_map(P, L)
    for _ in range(3):
        step()
    dense = {"state": dense_state(f)}
    dense_rng = np.random.default_rng(2)
    dense_mb = sum(v.nbytes for v in dense["state"].values()) / 1e6

    def dense_baseline(dense=dense, f=f):
        ids = np.sort(dense_rng.choice(L, 50, replace=False))
        z = slam.range_bearing_predict(np.zeros(3), world[ids])
        dense["state"] = dense_step(dense["state"], np.zeros(3), z, ids, f.model, f.motion_std, dense_rng,
                                    f.new_landmark_log_likelihood, 1.0)

    out.append(Case(
        group="slam",
        name=f"fastslam_step_{P}p_{L}lm, 50 observed",
        func=step,
        baseline=dense_baseline,
        baseline_name="dense numpy arrays, map copied on resample",
        target_ms=None if quick else 40.0,
        measure=lambda f=f, step=step, dense_mb=dense_mb: store_memory(f, step) | {"dense_mb": dense_mb},
    ))
    return out


def store_memory(f: slam.FastSLAM, step, n_steps: int = 10) -> dict[str, float]:
    """Memory of the landmark store over ``n_steps`` more calls of ``step``, in MB.

    ``store_mb``: blocks in use (shared ones once) with the block table, after the
    steps; ``allocated_mb``: the pool as allocated (free blocks too); ``step_growth_mb``:
    mean change of ``store_mb`` per step; ``copied_mb_per_step``: pool blocks written
    afresh per step (copies of shared blocks), which a resample later frees again.
    """
    before, copied = f.memory_bytes, f.copied_bytes
    for _ in range(n_steps):
        step()
    return {"store_mb": f.memory_bytes / 1e6, "allocated_mb": f.memory_allocated_bytes / 1e6,
            "step_growth_mb": (f.memory_bytes - before) / n_steps / 1e6,
            "copied_mb_per_step": (f.copied_bytes - copied) / n_steps / 1e6}
