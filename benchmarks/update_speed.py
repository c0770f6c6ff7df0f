"""Time one LaDiPS update and the share of each of its steps.

Run: ``python benchmarks/update_speed.py [--repeats 20]``

Settings measured (BLAS limited to one thread, as inside the learners):

* K = 10, dθ = 15, dx = 1, N = 500 — the paper's reaching setting;
* K = 1 (contextual MORE) with the same sizes;
* K = 10 with N = 1000 samples per update through sample reuse (500 new + 500 kept).

The rewards come from a contextual quadratic with a random negative definite curvature; the policy is
spread like an early iteration of the reaching task. The step shares are measured by timing the
learner's own functions (weights, reward model, both duals, gating reward models) inside the update, with
a profiler-free wrapper, so they add up to slightly less than the whole.

Last, the dominant step alone — the ten quadratic reward models of a K = 10 update — against a
straightforward reference run in the same process (per component: build the monomials, ``lstsq`` on
the weighted 500 × 153 system), with the ratio.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from collections.abc import Callable
from contextlib import contextmanager
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

import ladips
from ladips.learners import ladips as ladips_module

STEPS = {
    "weights": "subpolicy_weights",
    "reward model": "fit_quadratic_model",
    "duals (both layers)": "_minimise_dual",
    "gating models": "fit_gating_models",
}


def problem(K: int, n: int, rng: np.random.Generator) -> tuple[Any, ...]:
    d, dx = 15, 1
    means = rng.standard_normal((K, d))
    policy = ladips.GaussianMixturePolicy.from_means(means, np.eye(d), dim_context=dx)
    B = rng.standard_normal((d, d))
    H = B @ B.T / d + 0.1 * np.eye(d)
    x = rng.uniform(-0.5, 0.5, (n, dx))
    return policy, H, x


@contextmanager
def timed(store: dict[str, list[float]]) -> Any:
    """Wrap the module's step functions so that their time is added to ``store``."""
    originals = {}
    for label, name in STEPS.items():
        fn = getattr(ladips_module, name)
        originals[name] = fn

        def wrapper(*a: Any, _fn: Callable = fn, _label: str = label, **k: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return _fn(*a, **k)
            finally:
                store[_label][-1] += time.perf_counter() - t0

        setattr(ladips_module, name, wrapper)
    try:
        yield
    finally:
        for name, fn in originals.items():
            setattr(ladips_module, name, fn)


def bench(K: int, n_new: int, max_samples: int, repeats: int) -> None:
    rng = np.random.default_rng(0)
    policy, H, _ = problem(K, n_new, rng)
    times: list[float] = []
    steps: dict[str, list[float]] = defaultdict(list)
    for _ in range(repeats + 1):  # one warm-up
        learner = ladips.LaDiPS(
            policy,
            xi=1.0,
            epsilon=0.5,
            h=2.0,
            alpha=np.log(9.9) if K > 1 else 0.0,
            max_samples=max_samples,
        )
        if max_samples:
            x0 = rng.uniform(-0.5, 0.5, (max_samples - n_new, 1))
            t0_ = learner.ask(x0, rng)
            learner.tell(x0, t0_, -np.einsum("ni,ij,nj->n", t0_, H, t0_))
        x = rng.uniform(-0.5, 0.5, (n_new, 1))
        thetas = learner.ask(x, rng)
        rewards = -np.einsum("ni,ij,nj->n", thetas - x, H, thetas - x)
        for label in STEPS:
            steps[label].append(0.0)
        with timed(steps):
            t0 = time.perf_counter()
            learner.tell(x, thetas, rewards)
            times.append(time.perf_counter() - t0)
    times, shares = times[1:], {k: np.array(v[1:]) for k, v in steps.items()}
    total = np.median(times)
    n = max_samples if max_samples else n_new
    print(
        f"K={K:2d} dθ=15 dx=1 N={n:4d}{' (reuse)' if max_samples else '       '}: "
        f"median {1e3 * total:7.2f} ms over {repeats} updates"
    )
    for label, v in shares.items():
        print(f"    {label:16s} {1e3 * np.median(v):7.2f} ms  {100 * np.median(v) / total:5.1f} %")


def reference_reward_models(z: np.ndarray, r: np.ndarray, W: np.ndarray) -> list[np.ndarray]:
    """The straightforward way to the K reward models, for the ratio: per component, standardise,
    build the 500 × 153 monomials and solve the weighted least-squares problem with ``lstsq``."""
    out = []
    a, b = np.triu_indices(z.shape[1])
    for w in W:
        m = w @ z
        s = np.sqrt(w @ (z - m) ** 2)
        zs = (z - m) / s
        phi = np.concatenate([np.ones((len(z), 1)), zs, zs[:, a] * zs[:, b]], axis=1)
        sw = np.sqrt(w)[:, None]
        out.append(np.linalg.lstsq(sw * phi, sw[:, 0] * r, rcond=None)[0])
    return out


def bench_reward_models(repeats: int) -> None:
    """The dominant step alone: K = 10 reward models of N = 500, ours against the reference."""
    rng = np.random.default_rng(1)
    z = rng.standard_normal((500, 16))
    r = -np.sum(z**2, axis=1)
    W = rng.random((10, 500))
    W /= W.sum(axis=1, keepdims=True)
    times = {"ours": [], "reference": []}
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        for w in W:
            ladips_module.fit_quadratic_model(z, r, w)
        times["ours"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        reference_reward_models(z, r, W)
        times["reference"].append(time.perf_counter() - t0)
    ours, ref = (float(np.median(times[k][1:])) for k in ("ours", "reference"))
    print(
        f"10 quadratic reward models (500 × 153): ours {1e3 * ours:6.2f} ms, straightforward "
        f"lstsq reference {1e3 * ref:6.2f} ms, ratio {ref / ours:4.1f}x"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    with threadpool_limits(1, user_api="blas"):
        bench(10, 500, 0, args.repeats)
        bench(1, 500, 0, args.repeats)
        bench(10, 500, 1000, args.repeats)
        bench_reward_models(args.repeats)


if __name__ == "__main__":
    main()
