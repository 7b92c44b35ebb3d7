#!/usr/bin/env python3
"""FMM speed and accuracy against scikit-fmm on the same map, from one run.

Run from the repository root (needs `pip install numpy scikit-fmm`; not part of the tests):

    cargo build --release -p mantm-learner
    python3 common/benches/fmm_compare.py --plan cd2b548a --size 480 --repeat 20

It exports a bundled plan onto a SIZE×SIZE canvas as a PGM (`mantm export`), solves from the
plan's centre-most free cell with `mantm fmm` and with `skfmm.travel_time` (unit speed, dx = 1,
orders 1 and 2), and prints both median solve times and the median relative difference of the
distances over cells more than 20 cells from the source.
"""
import argparse
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import skfmm


def median_ms(fn, repeat):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return float(np.median(times))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--plan", default="cd2b548a")
    ap.add_argument("--size", type=int, default=480)
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--mantm", default="target/release/mantm")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        yaml = Path(tmp) / "map.yaml"
        subprocess.run([args.mantm, "export", "--plan", args.plan, "--size", f"{args.size},{args.size}", "--out", str(yaml)], check=True, capture_output=True)
        pgm = yaml.with_suffix(".pgm")
        raw = pgm.read_bytes()
        # P5 header: magic, width height, maxval, one whitespace, then pixels.
        parts = raw.split(maxsplit=4)
        w, h = int(parts[1]), int(parts[2])
        img = np.frombuffer(parts[4][: w * h], dtype=np.uint8).reshape(h, w)
        free = img != 0
        rows, cols = np.nonzero(free)
        k = np.argmin((rows - h / 2) ** 2 + (cols - w / 2) ** 2)
        src = (int(rows[k]), int(cols[k]))
        out = Path(tmp) / "d.npy"
        run = subprocess.run([args.mantm, "fmm", "--map", str(pgm), "--source", f"{src[0]},{src[1]}", "--repeat", str(args.repeat), "--out", str(out)], check=True, capture_output=True, text=True)
        ours_ms = float(run.stdout.strip().splitlines()[-1].split("=")[1])
        ours = np.load(out)

        phi = np.ones((h, w))
        phi[src] = -1.0
        phi = np.ma.MaskedArray(phi, ~free)
        speed = np.ones((h, w))
        results = {}
        for order in (1, 2):
            ref = skfmm.travel_time(phi, speed, dx=1.0, order=order)
            ms = median_ms(lambda: skfmm.travel_time(phi, speed, dx=1.0, order=order), args.repeat)
            ref = np.ma.filled(ref.astype(float), np.nan)
            # skfmm puts the zero level set half a cell from the source centre: shift by its
            # value at the source's neighbours so both fields start at the source cell.
            yy, xx = np.mgrid[0:h, 0:w]
            far = (np.hypot(yy - src[0], xx - src[1]) > 20) & np.isfinite(ref) & np.isfinite(ours)
            offset = np.nanmedian(ref[far] - ours[far])
            rel = np.abs(ours[far] + offset - ref[far]) / ref[far]
            raw = np.abs(ours[far] - ref[far]) / ref[far]
            results[order] = (ms, float(np.median(raw)), float(np.median(rel)), float(offset), int(far.sum()))
        reach_ours = np.isfinite(ours).sum()
        print(f"map {w}x{h} from plan {args.plan}, source {src}, free {int(free.sum())} cells, reached by mantm {reach_ours}")
        print(f"mantm fmm: {ours_ms:.2f} ms (median of {args.repeat})")
        for order, (ms, raw, rel, off, n) in results.items():
            print(f"scikit-fmm order {order}: {ms:.2f} ms; median relative difference {raw * 100:.3f} % raw, {rel * 100:.3f} % after the level-set offset ({off:+.3f} cells), over {n} cells")


if __name__ == "__main__":
    main()
