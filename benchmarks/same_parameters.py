"""Does a change keep training bitwise the same? The same short runs in two checkouts, compared.

    python benchmarks/same_parameters.py OTHER_CHECKOUT [--python OTHER_PYTHON]

Trains the same short runs (every model on the planar task, 2 rollouts of 4 envs, one
process, one thread) with this checkout and with ``OTHER_CHECKOUT`` (a git worktree of the
commit before the change, run with ``OTHER_PYTHON``, default this one), then compares every
parameter of the final models. Prints a Markdown table: a refactor must give 0 everywhere.
"""

from __future__ import annotations

import argparse
import io
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import torch as th

MODELS = ("cnn-gn", "cnn-mlp", "cnn-mlp-img", "gn", "mlp", "gn-any-arm", "cnn-gn-any-arm")
ARGS = [
    "--env", "planar", "--steps", "512", "--n-envs", "4", "--workers", "0",
    "--set", "n_steps=64", "--set", "batch_size=64", "--set", "eval_every=512",
    "--set", "eval_episodes=2", "--set", "update_threads=1",
]  # fmt: skip


def _train(checkout: Path, python: str, model: str, out: Path) -> Path:
    name = f"{model}-seed0"
    command = [python, "-m", "training.train", "--model", model, *ARGS, "--out", str(out)]
    subprocess.run(
        [*command, "--name", name],
        cwd=checkout,
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return out / name / "final_model.zip"


def _parameters(path: Path) -> dict[str, th.Tensor]:
    with zipfile.ZipFile(path) as archive:
        return th.load(io.BytesIO(archive.read("policy.pth")), weights_only=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("other", type=Path, help="the other checkout (e.g. a git worktree)")
    parser.add_argument("--python", default=sys.executable, help="the other checkout's Python")
    args = parser.parse_args(argv)
    here = Path(__file__).resolve().parents[1]
    print("| model | state-dict values | tensors that differ | largest difference |")
    print("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for model in MODELS:
            ours = _parameters(_train(here, sys.executable, model, Path(tmp) / "ours"))
            theirs = _parameters(_train(args.other, args.python, model, Path(tmp) / "theirs"))
            if ours.keys() != theirs.keys():
                print(f"| {model} | names differ: {sorted(ours.keys() ^ theirs.keys())} | | |")
                continue
            diffs = {k: (ours[k] - theirs[k]).abs().max().item() for k in ours}
            count = sum(t.numel() for t in ours.values())
            differ = sum(d > 0 for d in diffs.values())
            print(f"| {model} | {count:,} | {differ} of {len(diffs)} | {max(diffs.values()):g} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
