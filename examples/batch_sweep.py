"""A small sweep from Python: the star scene (its map and aimed shots) at two values of eq. 1's n.

    python examples/batch_sweep.py [--jobs 2]

The batch is the one a TOML batch file would give (docs/batch.md), built as a dict; it writes
recordings/star_sweep/: two videos with their summaries, contact_sheet.png and summary.csv/json,
then prints how much of the star each n kept. About half a minute on 2 cores.
"""
import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.commands.batch import batch_from_dict, report, run_batch  # noqa: E402

BATCH = {
    "batch": {"name": "star_sweep", "frames": 40, "size": "320x240", "color_mode": "fragment"},
    "runs": [{
        "scene": "star.toml",  # its shots are aimed around the star
        "set": {"wall.elements": 512, "wall.element_radius_m": 0.027, "sim.dt_s": 4.0e-5},  # a coarse, quick wall
        "sweep": {"fracture.n": [0.001, 30]},
    }],
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2, help="runs at once (default: 2)")
    args = parser.parse_args()
    batch = batch_from_dict(BATCH, source="examples/batch_sweep.py", base_dir=ROOT / "scenes",
                            out=ROOT / "recordings" / "star_sweep")
    result = run_batch(batch, jobs=args.jobs)
    print(report(result))
    for row in result.rows:
        iou = "-" if row["shape_iou"] is None else f"{row['shape_iou']:.2f}"
        print(f"n = {row['fracture.n']:<6g} {row['status']:<6} shape IoU {iou}, {row['fragment_count']} fragments, "
              f"final frame {row['final_frame']}")
    return result.exit_code


if __name__ == "__main__":
    sys.exit(main())
