"""Time one LaDiPS update and the share of each of its steps.

Run: ``python benchmarks/update_speed.py [--repeats 20]``

Settings measured (BLAS limited to one thread, as inside the learners):

* K = 10, dθ = 15, dx = 1, N = 500 — the paper's reaching setting;
* K = 1 (contextual MORE) with the same sizes;
* K = 8, dθ = 9, dx = 3, 50 new + 950 kept samples — the paper's table tennis setting (reuse of up
  to 1000 samples, nearly collinear 3-D contexts); the buffer is filled by 19 earlier updates, so
  the kept samples come from 19 different behaviour policies, and the reuse ESS is printed.

The rewards come from a contextual quadratic with a random negative definite curvature; the policy is
spread like an early iteration of the reaching task. Each setting prints the median and the shortest
update and their ratio to a reference timed right after each update in the same process: K plain
``lstsq`` fits of the reward model's size (:func:`reference_time`) — on a shared, loaded machine the
ratio and the shortest time are the figures to compare. The step shares are measured by timing the
learner's own functions (weights, reward model, both duals, gating reward models, the old and the new
sub-policies' densities, the sub-policy bounds checks) inside the update, with
a profiler-free wrapper, so they add up to slightly less than the whole.

Then two steps alone against straightforward references run in the same process, with the ratios:
the ten quadratic reward models of a K = 10 update (reference: per component, build the monomials,
``lstsq`` on the weighted 500 × 153 system) and the sub-policy duals of one update (reference:
scipy's L-BFGS-B on the same two-variable dual and gradient, as the first version did; ours: the
reduced one-variable dual, ω in closed form, Newton in log η).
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
import ladips.learners._dual
from ladips.learners import gating, subpolicy

STEPS = {  # label -> the (module, function) pairs the update calls
    "weights": ((subpolicy, "subpolicy_weights"),),
    "reward model": ((subpolicy, "fit_quadratic_model"),),
    "duals (both layers)": (
        (subpolicy, "minimise_dual"),
        (subpolicy, "increasing_root"),
        (gating, "minimise_dual"),
    ),
    "gating models": ((gating, "fit_gating_models"),),
    "densities": ((subpolicy, "_log_joint"), (subpolicy, "gaussian_log_density")),
    "bounds checks": ((subpolicy, "_checked"),),
}


def problem(K: int, d: int, dx: int, rng: np.random.Generator) -> tuple[Any, ...]:
    means = rng.standard_normal((K, d))
    policy = ladips.GaussianMixturePolicy.from_means(means, np.eye(d), dim_context=dx)
    B = rng.standard_normal((d, d))
    H = B @ B.T / d + 0.1 * np.eye(d)
    return policy, H


def contexts(n: int, dx: int, rng: np.random.Generator) -> np.ndarray:
    """U[−0.5, 0.5] for dx = 1; for dx = 3 nearly collinear like table tennis's (u, 2u, −u) + 1e-3 noise."""
    u = rng.uniform(-0.5, 0.5, (n, 1))
    if dx == 1:
        return u
    return np.concatenate([u, 2 * u, -u], axis=1) + 1e-3 * rng.standard_normal((n, 3))


def rewards(thetas: np.ndarray, x: np.ndarray, H: np.ndarray) -> np.ndarray:
    diff = thetas - x[:, :1]
    return -np.einsum("ni,ij,nj->n", diff, H, diff)


@contextmanager
def timed(store: dict[str, list[float]]) -> Any:
    """Wrap the module's step functions so that their time is added to ``store``."""
    originals = {}
    for label, functions in STEPS.items():
        for module, name in functions:
            fn = getattr(module, name)
            originals[module, name] = fn

            def wrapper(*a: Any, _fn: Callable = fn, _label: str = label, **k: Any) -> Any:
                t0 = time.perf_counter()
                try:
                    return _fn(*a, **k)
                finally:
                    store[_label][-1] += time.perf_counter() - t0

            setattr(module, name, wrapper)
    try:
        yield
    finally:
        for (module, name), fn in originals.items():
            setattr(module, name, fn)


def bench(K: int, d: int, dx: int, n_new: int, max_samples: int, repeats: int) -> None:
    """The first update of a fresh learner (cold: no warm start; median over ``repeats`` learners)
    and the next ``repeats`` updates of one run (warm-started duals; median), with step shares."""
    rng = np.random.default_rng(0)
    policy, H = problem(K, d, dx, rng)
    alpha = np.log(9.9) if K == 10 else (np.log(3.0) if K > 1 else 0.0)

    def learner() -> ladips.LaDiPS:
        new = ladips.LaDiPS(
            policy, xi=1.0, epsilon=0.5, h=2.0, alpha=alpha, max_samples=max_samples
        )
        for _ in range(max(max_samples - n_new, 0) // n_new):  # fill the buffer
            x0 = contexts(n_new, dx, rng)
            t0_ = new.ask(x0, rng)
            new.tell(x0, t0_, rewards(t0_, x0, H))
        return new

    def update(lr: ladips.LaDiPS, steps: dict[str, list[float]]) -> tuple[float, float, float]:
        """One update's time, its reuse ESS, and the time of the reference right after it."""
        x = contexts(n_new, dx, rng)
        thetas = lr.ask(x, rng)
        r = rewards(thetas, x, H)
        for label in STEPS:
            steps[label].append(0.0)
        with timed(steps):
            t0 = time.perf_counter()
            metrics = lr.tell(x, thetas, r)
            elapsed = time.perf_counter() - t0
        return elapsed, metrics["reuse_ess"], reference_time(K, metrics["n_samples"], d, dx)

    n = max_samples if max_samples else n_new
    head = f"K={K:2d} dθ={d:2d} dx={dx} N={n:4d}" + (f" ({n_new} new)" if max_samples else "")
    cold_steps: dict[str, list[float]] = defaultdict(list)
    cold = [update(learner(), cold_steps) for _ in range(repeats + 1)][1:]
    run, run_steps = learner(), defaultdict(list)
    warm = [update(run, run_steps) for _ in range(repeats + 1)][1:]
    for label, results, steps in (
        ("first update (cold)", cold, cold_steps),
        (f"next {repeats} updates of a run", warm, run_steps),
    ):
        times, ess, ref = (np.array(v) for v in zip(*results, strict=True))
        total = float(np.median(times))
        extra = f", reuse ESS {np.median(ess):.0f}" if max_samples else ""
        print(
            f"{head}, {label}: median {1e3 * total:7.2f} ms, shortest {1e3 * times.min():7.2f} ms; "
            f"ratio to {K} lstsq fits of the model's size run after each: median "
            f"{np.median(times / ref):5.3f}, of the shortest {times.min() / ref.min():5.3f}{extra}"
        )
        for step, v in steps.items():
            v = np.array(v[1:])
            print(
                f"    {step:20s} {1e3 * np.median(v):7.2f} ms  {100 * np.median(v) / total:5.1f} %"
            )


def bench_duals(repeats: int) -> None:
    """The K = 10 sub-policy duals of one reaching-size update: Newton against L-BFGS-B."""
    from scipy.optimize import minimize

    rng = np.random.default_rng(2)
    policy, H = problem(10, 15, 1, rng)
    x = contexts(500, 1, rng)
    thetas, _ = policy.sample(x, rng)
    r = rewards(thetas, x, H)
    z = np.concatenate([thetas, x], axis=1)
    log_joint = policy.joint_log_probs(x, thetas)
    focus = subpolicy.reward_focus(r)
    psi = ladips.linear_features(x)
    q_ctx = subpolicy.context_weights(policy.gating_log_probs(x))
    problems = []
    for j in range(10):
        w, _ = subpolicy.subpolicy_weights(log_joint, j, focus, np.ones(500))
        model = subpolicy.fit_quadratic_model(z, r, w)
        C = (psi * q_ctx[:, j, None]).T @ psi
        problems.append(
            subpolicy.SubpolicyProblem.build(
                policy.A[j], policy.cholesky[j], model, C, 1.0, policy.component_entropy()[j] - 2
            )
        )
    root = ladips.learners._dual.increasing_root
    times: dict[str, list[float]] = {"ours": [], "L-BFGS-B": []}
    gaps = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        ours = []
        for pb in problems:
            eta = root(lambda e, pb=pb: pb.reduced_slope(e)[:2], 1.0, pb.eta_min(), 1e8)
            ours.append(np.array([eta, pb.reduced_slope(eta)[2]]))
        times["ours"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ref = [
            minimize(
                lambda p, pb=pb: subpolicy.subpolicy_dual(p, pb),
                (1.0, 1.0),
                jac=True,
                method="L-BFGS-B",
                bounds=[(pb.eta_min(), 1e8), (0.0, 1e8)],
                options={"ftol": 1e-14, "gtol": 1e-10, "maxiter": 1000},
            ).fun
            for pb in problems
        ]
        times["L-BFGS-B"].append(time.perf_counter() - t0)
        gaps.append(
            max(
                subpolicy.subpolicy_dual(o, pb)[0] - f
                for o, f, pb in zip(ours, ref, problems, strict=True)
            )
        )
    a, b = (float(np.median(times[k][1:])) for k in ("ours", "L-BFGS-B"))
    print(
        f"10 sub-policy duals (cold start): reduced 1-D Newton {1e3 * a:6.2f} ms, L-BFGS-B on "
        f"(η, ω) {1e3 * b:6.2f} ms, ratio {b / a:4.1f}x; dual value ours − L-BFGS-B ≤ {max(gaps):.1e}"
    )


def reference_time(K: int, n: int, d: int, dx: int) -> float:
    """Seconds of the reference of the ratio: K plain ``lstsq`` fits of the reward model's size
    (n samples, all monomials of degree ≤ 2 of z = (θ, x)), as :func:`reference_reward_models`."""
    rng = np.random.default_rng(3)
    z = rng.standard_normal((n, d + dx))
    W = np.full((K, n), 1.0 / n)
    t0 = time.perf_counter()
    reference_reward_models(z, -np.sum(z**2, axis=1), W)
    return time.perf_counter() - t0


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
            subpolicy.fit_quadratic_model(z, r, w)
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
        bench(10, 15, 1, 500, 0, args.repeats)
        bench(1, 15, 1, 500, 0, args.repeats)
        bench(8, 9, 3, 50, 1000, args.repeats)
        bench_reward_models(args.repeats)
        bench_duals(args.repeats)


if __name__ == "__main__":
    main()
