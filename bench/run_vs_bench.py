#!/usr/bin/env python3
"""Does `softjam-sim run` give users the speed that `softjam-sim bench` reports?

For each case of the peer protocol (the peers' own initial configuration, fixed dt = 0.05,
skin 0.3), this times the same steps both ways, alternated for --rounds rounds:
- `softjam-sim run` with the default recording (diagnostics every step, zstd, no frames) for
  100 + S steps and for 100 steps; the difference of the two run-loop wall times (as the run
  prints them) is the cost of steps 100..100 + S, without start-up and the initial list build;
- `softjam-sim bench --protocol peer` (100 warm-up steps, S timed), the same steps with no
  recorder.
S is --steps (default 1500: at d = 2, N = 2^14 that is about half a second, where 500 steps,
a fifth of a second, moved by ±30 % between rounds on a shared machine).
It prints the medians in particle-steps per second and run / bench.

Run from the project root after `cargo build --release` (the peers' venv is only needed to
write the initial configurations, as bench/compare_peers.py does):
    /tmp/peers/venv/bin/python bench/run_vs_bench.py --rounds 3
"""
import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from compare_peers import CASES, softjam_bin, write_csv  # noqa: E402

NO_FRAMES = "version = 1\n[frames]\nper_decade = 0\n"


def run_wall(d, n, phi, csv, steps, threads, tmp):
    cfg = os.path.join(tmp, "run.toml")
    with open(cfg, "w") as f:
        f.write(NO_FRAMES)
    out = subprocess.run([softjam_bin(), "run", "--config", cfg, "--init", csv, "--dim", str(d), "--n", str(n),
                          "--phi", str(phi), "--dt", "0.05", "--steps", str(steps), "--threads", str(threads),
                          "--out", os.path.join(tmp, "run.mcap")], capture_output=True, text=True, check=True)
    m = re.search(r"wall ([0-9.eE+-]+) s", out.stdout + out.stderr)
    if not m:
        raise SystemExit(f"no wall time in the run's summary: {out.stderr}")
    return float(m.group(1))


def bench(d, n, csv_dir, threads, steps):
    out = subprocess.run([softjam_bin(), "bench", "--json", "--protocol", "peer", "--dim", str(d), "--n", str(n),
                          "--threads", str(threads), "--init-dir", csv_dir, "--steps", str(steps)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])["particle_steps_per_s"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=1500, help="timed steps after the 100 warm-up steps")
    ap.add_argument("--case", action="append", help="d,n,phi (default: every case of compare_peers)")
    a = ap.parse_args()
    cases = [tuple(t(v) for t, v in zip((int, int, float), c.split(","))) for c in a.case] if a.case else CASES
    print(f"{'case':20} {'run':>10} {'bench':>10} {'run/bench':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        for d, n, phi in cases:
            csv = write_csv(d, n, phi, tmp)
            runs, benches = [], []
            for _ in range(a.rounds):
                w_all = run_wall(d, n, phi, csv, 100 + a.steps, a.threads, tmp)
                w100 = run_wall(d, n, phi, csv, 100, a.threads, tmp)
                runs.append(a.steps * n / (w_all - w100))
                benches.append(bench(d, n, tmp, a.threads, a.steps))
            r, b = statistics.median(runs), statistics.median(benches)
            print(f"d={d} N=2^{n.bit_length() - 1} phi={phi:<5} {r:10.3e} {b:10.3e} {r / b:9.2f}", flush=True)


if __name__ == "__main__":
    main()
