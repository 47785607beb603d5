#!/usr/bin/env python3
"""softjam against the peers of ../shared/peers, side by side in one run.

For each case of the peer protocol (uniform start, 100 warm-up steps at fixed dt = 0.05, 500
timed steps, skin 0.3), this takes the peers' own initial configuration, converts it to the CSV
that `softjam-sim --init` reads, and alternates LAMMPS (serial and 2 MPI ranks) with
`softjam-sim bench` (1 and 2 threads) for --rounds rounds, so machine noise hits both alike.
It prints medians, the speed ratio softjam(2 threads) / LAMMPS(MPI x 2) with the lowest and
highest ratio of a single round (how far the machine moved it), softjam's 2 threads / 1 thread,
what two independent 1-thread runs started together do against one (`2x1T/1T`: the most
that the host's two cores gave in that round, whatever the program), and the relative
difference of the energy per particle after the 600 steps.

Set-up of the peers: ../shared/peers/README.md (a venv at /tmp/peers/venv). Run with that
venv's python from the project root, after `cargo build --release`:
    /tmp/peers/venv/bin/python bench/compare_peers.py --rounds 3
"""
import argparse
import json
import os
import statistics
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
PEERS = os.path.normpath(os.path.join(ROOT, "..", "shared", "peers"))
sys.path.insert(0, PEERS)
import common  # noqa: E402  (the peers' shared model definition)

CASES = [(2, 1 << 14, 0.9), (2, 1 << 16, 0.9), (2, 1 << 18, 0.9), (3, 1 << 16, 0.7)]


def softjam_bin():
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(os.path.expanduser("~"), ".cache", "softjam-target"))
    return os.path.join(target, "release", "softjam-sim")


def write_csv(d, n, phi, out_dir):
    x, _ = common.get_initial(n, d, phi, 0)
    radii = common.RADII[common.species(n)]
    path = os.path.join(out_dir, f"init_d{d}_n{n}_phi{phi}_s0.csv")
    if not os.path.exists(path):
        cols = ["x", "y", "z"][:d] + ["radius"]
        with open(path, "w") as f:
            f.write(",".join(cols) + "\n")
            for row, r in zip(x, radii):
                f.write(",".join(repr(float(v)) for v in row) + "," + repr(float(r)) + "\n")
    return path


def lammps(d, n, phi, mode):
    out = subprocess.run([sys.executable, "lammps_bench.py", "--d", str(d), "--n", str(n), "--phi", str(phi),
                          "--mode", mode, "--reps", "1"], cwd=PEERS, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def softjam_cmd(d, n, csv_dir, threads):
    return [softjam_bin(), "bench", "--json", "--protocol", "peer", "--dim", str(d), "--n", str(n),
            "--threads", str(threads), "--init-dir", csv_dir]


def softjam(d, n, csv_dir, threads):
    out = subprocess.run(softjam_cmd(d, n, csv_dir, threads), capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def softjam_pair(d, n, csv_dir):
    """Two 1-thread runs started together: their particle-steps/s added (each times its own
    window, and the two windows overlap but for the start-up skew)."""
    procs = [subprocess.Popen(softjam_cmd(d, n, csv_dir, 1), stdout=subprocess.PIPE, text=True) for _ in range(2)]
    total = 0.0
    for p in procs:
        out, _ = p.communicate()
        if p.returncode != 0:
            raise subprocess.CalledProcessError(p.returncode, p.args)
        total += json.loads(out.strip().splitlines()[-1])["particle_steps_per_s"]
    return total


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--only-n", type=int, default=None)
    args = ap.parse_args()
    csv_dir = os.path.join(os.environ.get("PEERS_DATA", "/tmp/peers/data"), "csv")
    os.makedirs(csv_dir, exist_ok=True)
    print(f"{'case':<18} {'LAMMPS 1':>10} {'LAMMPS MPI2':>12} {'softjam 1T':>11} {'softjam 2T':>11} "
          f"{'2T/MPI2':>8} {'per round':>10} {'2T/1T':>6} {'per round':>10} {'2x1T/1T':>8} {'E/N softjam':>22} {'E/N LAMMPS':>22} {'rel diff':>9} {'B/N':>6}")
    for d, n, phi in CASES:
        if args.only_n and n != args.only_n:
            continue
        write_csv(d, n, phi, csv_dir)
        res = {"l1": [], "l2": [], "s1": [], "s2": [], "p1": []}
        e_l = e_s = None
        bpn = None
        for _ in range(args.rounds):
            a = lammps(d, n, phi, "serial")
            b = lammps(d, n, phi, "mpi2")
            s1 = softjam(d, n, csv_dir, 1)
            s2 = softjam(d, n, csv_dir, 2)
            res["p1"].append(softjam_pair(d, n, csv_dir))
            res["l1"].append(a["particle_steps_per_s_median"])
            res["l2"].append(b["particle_steps_per_s_median"])
            res["s1"].append(s1["particle_steps_per_s"])
            res["s2"].append(s2["particle_steps_per_s"])
            e_l, e_s, bpn = b["E_per_particle_end"], s2["e_per_particle_end"], s2["peak_bytes_per_particle"]
        m = {k: statistics.median(v) for k, v in res.items()}
        rel = abs(e_s - e_l) / abs(e_l)
        # The ratio within each round (its two runs seconds apart): how far the machine moved it.
        per_round = [s / l for s, l in zip(res["s2"], res["l2"])]
        spread = f"{min(per_round):.2f}-{max(per_round):.2f}"
        threads_round = [b / a for a, b in zip(res["s1"], res["s2"])]
        threads_spread = f"{min(threads_round):.2f}-{max(threads_round):.2f}"
        print(f"d={d} N=2^{n.bit_length() - 1:<2} phi={phi:<4} {m['l1']:>10.3e} {m['l2']:>12.3e} {m['s1']:>11.3e} "
              f"{m['s2']:>11.3e} {m['s2'] / m['l2']:>8.2f} {spread:>10} {m['s2'] / m['s1']:>6.2f} {threads_spread:>10} {m['p1'] / m['s1']:>8.2f} {e_s:>22.15e} {e_l:>22.15e} {rel:>9.1e} {bpn:>6.0f}",
              flush=True)


if __name__ == "__main__":
    main()
