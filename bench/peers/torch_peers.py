"""PyTorch peers of `wdrq bench`: sgemm on the trainer's shapes and the DR target.

Prints one JSON object. Run by `cargo xtask bench --peer` in a throwaway virtual environment,
on the same machine and in the same run as `wdrq bench --json`, so the ratios it prints
compare like with like.
"""

import json
import time

import torch


def best_rate(fn, flops, budget=0.05, rounds=5):
    """Best rate (flops / s) over `rounds` timed runs of about `budget` seconds each."""
    fn()
    best = 0.0
    for _ in range(rounds):
        reps = 1
        while True:
            t0 = time.perf_counter()
            for _ in range(reps):
                fn()
            dt = time.perf_counter() - t0
            if dt >= budget:
                best = max(best, flops * reps / dt)
                break
            reps *= 2
    return best


def gemm_figures():
    """Single-thread sgemm GFLOP/s on 1024^3 and on the trainer's forward products."""
    torch.set_num_threads(1)
    out = {}
    for m, k, n in [(1024, 1024, 1024), (32, 150, 150), (2048, 150, 150), (10000, 150, 150), (32, 150, 9)]:
        a = torch.rand(m, k)
        b = torch.rand(k, n)
        c = torch.empty(m, n)
        rate = best_rate(lambda: torch.mm(a, b, out=c), 2.0 * m * k * n)
        out[f"{m}x{k}x{n}"] = rate / 1e9
    return out


def dr_target(threads=2, batch=32, samples=10_000):
    """Next-state evaluations/s of the DR target: Q of every (state, sample) next state, the
    max over moves and the mean over samples, for a batch of 32 at N = 1e4 (8-150-150-9)."""
    torch.set_num_threads(threads)
    net = torch.nn.Sequential(
        torch.nn.Linear(8, 150), torch.nn.ReLU(),
        torch.nn.Linear(150, 150), torch.nn.ReLU(),
        torch.nn.Linear(150, 9),
    )
    states = torch.rand(batch, samples, 8)

    @torch.no_grad()
    def step():
        q = net(states.view(-1, 8)).view(batch, samples, 9)
        return q.max(dim=2).values.mean(dim=1)

    step()
    reps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < 2.0:
        step()
        reps += 1
    dt = time.perf_counter() - t0
    return batch * samples * reps / dt


def main():
    print(json.dumps({
        "torch": torch.__version__,
        "mkldnn": torch.backends.mkldnn.is_available(),
        "sgemm_gflops_1_thread": gemm_figures(),
        "dr_target_evals_per_second_2_threads": dr_target(),
    }))


if __name__ == "__main__":
    main()
