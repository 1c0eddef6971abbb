"""``canonnav labels DATASET``: compute the pseudo-labels of every shard (Supplementary S1.2), resumably.

Shards whose labels exist and are current (same shard sha256, same config) are skipped unless --force;
``--shard i/n`` takes every n-th shard of the index starting at i so machines can split a dataset;
``--workers N`` labels N shards at a time in worker processes; ``--ray [ADDRESS]`` labels them as Ray tasks
(a local Ray instance, or a cluster whose workers see the dataset). Labels are written atomically.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from pathlib import Path

from tqdm import tqdm

from canonnav.dataset import DatasetIndex, open_dataset

from .labels import LabelConfig, label_shard, labels_are_current

__all__ = ["build_parser", "label_or_error", "run", "main", "parse_shard_spec", "select_shards"]

logger = logging.getLogger(__name__)


def parse_shard_spec(text: str) -> tuple[int, int]:
    """``"i/n"`` -> (i, n) with 0 <= i < n."""
    try:
        i, n = (int(part) for part in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--shard must be i/n (e.g. 0/4), got {text!r}") from None
    if not 0 <= i < n:
        raise argparse.ArgumentTypeError(f"--shard i/n needs 0 <= i < n, got {text!r}")
    return i, n


def _positive_int(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return int(text)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = parser or argparse.ArgumentParser(prog="canonnav labels", description=__doc__, allow_abbrev=False)
    p.add_argument("dataset", type=Path, help="dataset root (holds dataset.json)")
    p.add_argument("--workers", type=_positive_int, default=1, help="worker processes (default 1: in this process)")
    p.add_argument("--shard", type=parse_shard_spec, default=(0, 1), metavar="I/N",
                   help="label only every N-th shard starting at I (0-based), e.g. 0/4 .. 3/4 on four machines")
    p.add_argument("--resample-m", type=float, default=LabelConfig.resample_m,
                   help="SoR resampling step along the expert path, metres (default 0.33)")
    p.add_argument("--force", action="store_true", help="recompute labels that are already current")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="label the shards as Ray tasks: alone, a local Ray instance on this machine's cores; with an "
                        "address (ray://HEAD:10001, auto), an existing cluster (extra [cluster])")
    return p


def select_shards(index: DatasetIndex, part: tuple[int, int]) -> list[Path]:
    """Shards of part (i, n) of the index: index.shards[i::n]."""
    i, n = part
    return index.shards[i::n]


def _open(root: Path) -> DatasetIndex:
    index = open_dataset(root)
    missing = [str(p) for p in index.shards if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"{root}: {len(missing)} shard file(s) listed in dataset.json are missing: "
                                f"{', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}")
    return index


def label_or_error(shard: Path, out: Path, config: LabelConfig) -> tuple[int | None, str | None]:
    """(samples, None) or (None, message): one shard's labels, its failure as data (for a Ray task)."""
    try:
        return label_shard(shard, out, config), None
    except (OSError, ValueError, KeyError) as exc:
        return None, str(exc)


def _label_ray(index: DatasetIndex, todo: list[Path], config: LabelConfig) -> dict[Path, str]:
    from canonnav.cluster import ray_map

    jobs = [(shard, index.label_path(shard), config) for shard in todo]
    return {todo[i]: message for i, (_, message) in ray_map(label_or_error, jobs, "labels (ray)", "shard")
            if message is not None}


def _label_all(index: DatasetIndex, todo: list[Path], config: LabelConfig, workers: int) -> dict[Path, str]:
    """Label ``todo`` (with a progress bar); returns {shard: error message} for the shards that failed."""
    errors: dict[Path, str] = {}
    with tqdm(total=len(todo), unit="shard", desc="labels") as bar:
        if workers == 1:
            for shard in todo:
                try:
                    bar.set_postfix(samples=label_shard(shard, index.label_path(shard), config))
                except (OSError, ValueError, KeyError) as exc:
                    errors[shard] = str(exc)
                bar.update()
            return errors
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures: dict[Future[int], Path] = {
                pool.submit(label_shard, shard, index.label_path(shard), config): shard for shard in todo}
            for future in as_completed(futures):
                try:
                    bar.set_postfix(samples=future.result())
                except Exception as exc:  # noqa: BLE001 - reported per shard, the others go on
                    errors[futures[future]] = str(exc)
                bar.update()
    return errors


def run(args: argparse.Namespace) -> int:
    try:
        config = LabelConfig(resample_m=args.resample_m)
        index = _open(args.dataset)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        print(f"canonnav labels: error: {exc}", file=sys.stderr)
        return 2
    shards = select_shards(index, args.shard)
    todo = shards if args.force else [s for s in shards if not labels_are_current(index, s, config)]
    print(f"{len(shards)} shard(s) in part {args.shard[0]}/{args.shard[1]}: {len(shards) - len(todo)} current, "
          f"{len(todo)} to label", file=sys.stderr)
    start = time.perf_counter()
    if args.ray is not None:
        from canonnav.cluster import ray_session

        try:
            with ray_session(None if args.ray == "local" else args.ray):
                errors = _label_ray(index, todo, config)
        except ImportError as exc:
            print(f"canonnav labels: error: {exc}", file=sys.stderr)
            return 2
    else:
        errors = _label_all(index, todo, config, args.workers)
    for shard, message in errors.items():
        print(f"canonnav labels: error: {shard}: {message} (run `canonnav validate {index.root}`)", file=sys.stderr)
    print(f"labelled {len(todo) - len(errors)} shard(s) in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    return 2 if errors else 0


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    return run(build_parser().parse_args(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
