"""Same-sitting comparisons with another commit's code: the ``--baseline REV`` of the benchmark scripts.

A benchmark script that takes ``--baseline REV`` re-runs itself in subprocesses, alternating between this tree and a
git worktree of ``REV`` (``run_grid.checkout``) for ``pairs`` rounds; each subprocess imports its own tree's
``lerobot_hep`` (``PYTHONPATH``) and writes its figures as JSON. Alternating keeps a shared machine's slow drifts out
of the ratios, so they hold where absolute speeds differ between machines.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

THIS_TREE = "this tree"


def run_alternating(script: str | Path, rev: str, pairs: int, args: Sequence[str],
                    summary: Sequence[str] = ()) -> tuple[str, dict[str, list[dict]]]:
    """Run ``python script *args --json OUT`` ``pairs`` times on each tree, alternating.

    The script must write ``{"source": <the lerobot_hep directory it imported>, "figures": {name: number}}`` to
    ``OUT``. Returns ``REV``'s short hash and the figures of every run per tree (``"this tree"``, ``"baseline
    <sha>"``); prints the ``summary`` figures of each run as it lands. Raises RuntimeError when a run imported
    another tree's package.
    """
    # imported here: the runs import this module too, under the baseline's lerobot_hep, which may predate these
    from run_grid import REPO, checkout

    baseline_tree, sha = checkout(REPO / "benchmarks" / "results", rev)
    trees = {THIS_TREE: REPO, f"baseline {sha}": baseline_tree}
    runs: dict[str, list[dict]] = {name: [] for name in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(pairs):
            for name, tree in trees.items():
                out = Path(tmp) / f"{i}_{len(runs[name])}_{name.replace(' ', '_')}.json"
                env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tree), os.environ.get("PYTHONPATH", "")])}
                subprocess.run([sys.executable, str(script), *args, "--json", str(out)], env=env, check=True,
                               stdout=subprocess.DEVNULL)
                result = json.loads(out.read_text())
                if Path(result["source"]).resolve() != (tree / "lerobot_hep").resolve():
                    raise RuntimeError(f"{name} imported lerobot_hep from {result['source']}, not from {tree}")
                runs[name].append(result["figures"])
                shown = ", ".join(f"{k} {result['figures'][k]:.1f}" for k in summary)
                print(f"pair {i + 1}/{pairs} {name}: {shown}", flush=True)
    return sha, runs


def print_ratios(title: str, sha: str, runs: dict[str, list[dict]], keys: Sequence[str]) -> dict[str, float]:
    """Print the median of each key (a time: lower is faster) per tree and ``baseline / this tree`` (higher = this
    tree faster); returns those ratios."""
    base_name = f"baseline {sha}"
    medians = {name: {k: statistics.median(r[k] for r in rows) for k in keys} for name, rows in runs.items()}
    base, this = medians[base_name], medians[THIS_TREE]
    pairs = len(runs[THIS_TREE])
    print(f"\n[{title}, median of {pairs} alternating pairs]")
    print(f"  {'':28s} {base_name:>16s} {THIS_TREE:>12s} {'ratio':>8s}")
    ratios = {}
    for k in keys:
        ratios[k] = base[k] / this[k]
        print(f"  {k:28s} {base[k]:16.1f} {this[k]:12.1f} {ratios[k]:8.2f}")
    return ratios


def write_figures(path: Path, figures: dict[str, float]) -> None:
    """The JSON :func:`run_alternating` reads: ``figures`` and the ``lerobot_hep`` directory this process imported."""
    import lerobot_hep

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"source": str(Path(lerobot_hep.__file__).parent), "figures": figures}, indent=2))
