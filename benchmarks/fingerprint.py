"""Fingerprint of the learners: a hash of every result array of a fixed set of short seeded runs.

Run: ``python benchmarks/fingerprint.py [--out FILE.json] [--arrays FILE.npz] [--compare FILE.json]``

The runs (:data:`RUNS`): LaDiPS, HiREPS, contextual MORE and C-REPS on the quadratic task, reaching
(ideal tracking) and table tennis (fast physics), each without and with sample reuse (4 batches;
table tennis 1000 samples, as in the paper), a few
iterations each (every one in memory through :func:`~ladips.experiments.trial.run_trial`, BLAS
single-threaded as in a real trial). Every array of a trial's result (per-iteration metrics, the
learner's own ``tell_*`` metrics, the final policy, the best-sub-policy curve, …) is hashed
(SHA-256 of dtype, shape and bytes). Two checkouts give the same fingerprint only if every seeded
run gives bit-identical numbers.

``--out`` saves the hashes (JSON), ``--arrays`` the arrays themselves (npz, for the size of a
difference); ``--compare FILE`` reads a saved fingerprint and prints the runs and arrays that differ
(with the largest absolute difference where an npz of the same name sits beside the JSON), exiting
with status 1 if any does. Takes about a minute on one core.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ladips.experiments.config import ExperimentConfig
from ladips.experiments.trial import run_trial

RUNS: dict[str, dict[str, Any]] = {}
"""name -> ExperimentConfig fields of the fingerprint's runs."""

_TASKS = {
    "quadratic": {"task": "quadratic", "samples": 60, "iterations": 8},
    "reaching": {
        "task": "reaching",
        "task_options": {"tracking": "ideal"},
        "samples": 200,
        "iterations": 6,
    },
    "table-tennis": {
        "task": "table-tennis",
        "task_options": {"simulator": "fast"},
        "samples": 50,
        "iterations": 10,
    },
}
_LEARNERS = {
    "ladips": {"algorithm": "ladips", "components": None},
    "hireps": {"algorithm": "hireps", "components": None},
    "more": {"algorithm": "more", "components": 1},
    "creps": {"algorithm": "creps", "components": 1},
}
for _task, _task_fields in _TASKS.items():
    for _learner, _learner_fields in _LEARNERS.items():
        for _reuse in (False, True):
            fields = {**_task_fields, **_learner_fields, "trials": 1, "seed": 7, "eval_samples": 4}
            if _learner == "ladips" and _task != "table-tennis":
                fields["components"] = 4 if _task == "quadratic" else 10
            if fields["components"] is None:
                del fields["components"]
            kept = 20 if _task == "table-tennis" else 4  # table tennis: the paper's 1000
            fields["max_samples"] = kept * fields["samples"] if _reuse else 0
            RUNS[f"{_learner}/{_task}/{'reuse' if _reuse else 'fresh'}"] = fields


def digest(array: np.ndarray) -> str:
    """SHA-256 of an array's dtype, shape and bytes (C order)."""
    array = np.ascontiguousarray(array)
    h = hashlib.sha256(f"{array.dtype.str}{array.shape}".encode())
    h.update(array.tobytes())
    return h.hexdigest()[:16]


def fingerprint(runs: dict[str, dict[str, Any]]) -> tuple[dict, dict[str, np.ndarray]]:
    """({run: {array: hash}}, {"run:array": array}) of ``runs``."""
    hashes: dict[str, dict[str, str]] = {}
    arrays: dict[str, np.ndarray] = {}
    for name, fields in runs.items():
        t0 = time.perf_counter()
        result = run_trial(ExperimentConfig(**fields), 0)
        hashes[name] = {k: digest(np.asarray(v)) for k, v in sorted(result.arrays.items())}
        arrays |= {f"{name}:{k}": np.asarray(v) for k, v in result.arrays.items()}
        print(f"{name:28s} {len(hashes[name]):3d} arrays  {time.perf_counter() - t0:5.1f} s")
    return hashes, arrays


def compare(hashes: dict, arrays: dict[str, np.ndarray], path: Path) -> int:
    """Print what differs from the fingerprint at ``path`` (its runs that were run here); the
    number of differing arrays."""
    ref = {k: v for k, v in json.loads(path.read_text()).items() if k in hashes}
    npz = path.with_suffix(".npz")
    ref_arrays = np.load(npz, allow_pickle=False) if npz.exists() else None
    differ = 0
    for name in sorted(set(ref) | set(hashes)):
        if name not in ref or name not in hashes:
            print(f"{name}: only in {'the reference' if name in ref else 'this checkout'}")
            differ += 1
            continue
        for key in sorted(set(ref[name]) | set(hashes[name])):
            if ref[name].get(key) == hashes[name].get(key):
                continue
            differ += 1
            size = ""
            full = f"{name}:{key}"
            if ref_arrays is not None and full in ref_arrays.files and full in arrays:
                a, b = ref_arrays[full], arrays[full]
                if a.shape == b.shape and a.dtype.kind in "fiub" and b.dtype.kind in "fiub":
                    diff = np.abs(a.astype(float) - b.astype(float))
                    size = f"  max |Δ| {np.nanmax(diff) if diff.size else 0.0:.3g}"
            print(f"DIFF {name} {key}{size}")
    total = sum(len(v) for v in hashes.values())
    print(
        f"{len(hashes)} runs, {total} arrays: "
        + ("IDENTICAL" if not differ else f"{differ} DIFFER")
    )
    return differ


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="save the hashes here (JSON)")
    parser.add_argument("--arrays", type=Path, help="save the arrays here (npz)")
    parser.add_argument("--compare", type=Path, help="a saved fingerprint to compare with")
    parser.add_argument("--only", help="run only the runs whose name contains this")
    args = parser.parse_args()
    runs = {k: v for k, v in RUNS.items() if args.only is None or args.only in k}
    hashes, arrays = fingerprint(runs)
    if args.out:
        args.out.write_text(json.dumps(hashes, indent=1, sort_keys=True) + "\n")
    if args.arrays:
        np.savez_compressed(args.arrays, **arrays)
    whole = hashlib.sha256(json.dumps(hashes, sort_keys=True).encode()).hexdigest()[:16]
    print(f"fingerprint {whole}")
    if args.compare:
        sys.exit(1 if compare(hashes, arrays, args.compare) else 0)


if __name__ == "__main__":
    main()
