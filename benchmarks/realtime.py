"""Real-time figures of the issue on performance, as ratios against the reference measured in the same process:
the published VECTOR 64x2 velocity model run its authors' way (finite differences, the GRU in torch, Euler steps).
The reference and what it is compared with take turns in rounds (the order rotating), and each ratio is the median
of the rounds' ratios, printed with their quartiles: load that comes and goes on a shared machine then falls on
both sides of a ratio.

- streaming: the shipped model's ``update(t, p)`` + ``forecast()`` per new sample vs the reference's cost per
  forecast, one thread (target: 6x faster); the same for the opt-in mirror average and shipped ensemble;
- batch: ``predict_batch`` of 1,024 windows, front end included, vs the reference's throughput, two threads
  (target: 2x); the same for the mirror average;
- front end: a 20,000-sample flight filtered and smoothed (target: at most 0.2 s);
- the network alone, by engine (the compiled default, onnxruntime on the exported graph, torch), for one
  window and for 1,024, and how close the batch comes to NumPy's float32 product rate: the network's multiply-adds
  per forecast counted from its shapes against NumPy's float32 matrix product measured here.

    python benchmarks/realtime.py [--vector ../shared/data/vector/sim/vel_white_64x2.pth] [--repeat 5] [--model M.npz]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, existing_file, positive_int  # noqa: E402
from _timing import interleaved_times, median_ratio, median_time, ratio_spread  # noqa: E402

from hybridtraj import Predictor  # noqa: E402
from hybridtraj._paths import ensemble_model_paths  # noqa: E402
from hybridtraj.estimators import KalmanFrontEnd  # noqa: E402
from hybridtraj.learned import LearnedForecaster, default_model_path, load_checkpoint, load_vector  # noqa: E402
from hybridtraj.learned.export import export_onnx  # noqa: E402
from hybridtraj.learned.model import displacements  # noqa: E402
from hybridtraj.synth import simulate_flights  # noqa: E402

DEFAULT_VECTOR = Path(__file__).resolve().parents[2] / "shared" / "data" / "vector" / "sim" / "vel_white_64x2.pth"


def two_cpus() -> str:
    """Hold the process to two of the CPUs it may use, as the issue's "two threads" means (the compiled
    paths split a batch over every CPU the process may run on); returns what was done, for the output."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux: nothing to hold, say so
        return f"{os.cpu_count()} CPUs (not held to two: no sched_setaffinity here)"
    if len(cpus) > 2:
        os.sched_setaffinity(0, set(cpus[:2]))
        return f"held to CPUs {cpus[0]} and {cpus[1]} of {len(cpus)}"
    return f"{len(cpus)} CPU{'s' if len(cpus) > 1 else ''}"


def reference(ck, hist: np.ndarray) -> np.ndarray:  # noqa: ANN001
    """The authors' pipeline on histories (B, 21, 3) already on the 0.1 s grid (a white-normalised velocity
    model: main refuses any other)."""
    v = np.diff(hist, axis=1) / 0.1
    v = np.concatenate([v, v[:, -1:]], axis=1)
    x = (v - ck.stats["input_mean"]) @ ck.stats["L_matrix"].T
    with torch.no_grad():
        y, _ = ck.net(torch.as_tensor(x, dtype=torch.float32))
    vel = y.numpy() @ np.linalg.inv(ck.stats["L_matrix"].T) + ck.stats["input_mean"]
    return hist[:, -1:] + np.cumsum(vel * 0.1, axis=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--vector", default=str(DEFAULT_VECTOR))
    ap.add_argument("--repeat", type=positive_int, default=5)
    ap.add_argument(
        "--model", type=existing_file, default=None, help="checkpoint to time in place of the shipped model"
    )
    args = ap.parse_args()
    if not Path(args.vector).is_file():
        sys.exit(f"the reference checkpoint {args.vector} is missing")
    ck = load_vector(args.vector)
    if ck.kind != "vel" or ck.norm != "white":
        sys.exit(
            f"the reference must be a white-normalised velocity model (vel_white_*.pth), as the issue's is; got "
            f"{Path(args.vector).name} ({ck.kind}, {ck.norm})"
        )
    print(f"machine: {two_cpus()}")
    # flown at 100 Hz (the quadrotor's integration rate) and sampled at 10 Hz: integrating the vehicle at
    # 10 Hz itself diverges for some flights
    sim = simulate_flights(8, duration=60.0, rate=100.0, seed=2)
    rng = np.random.default_rng(0)
    t = sim.times[::10]
    P = sim.positions[:, ::10] + rng.normal(0, 0.05, sim.positions[:, ::10].shape)
    idx = rng.integers(0, t.shape[0] - 21, 1024)[:, None] + np.arange(21)
    which = rng.integers(0, 8, 1024)
    T, X = t[idx], P[which[:, None], idx]
    pred = Predictor.load(args.model)

    torch.set_num_threads(1)
    n_stream = 40  # forecasts per stream (after 20 updates to fill it), and reference forecasts per round

    def streamer(pr: Predictor):  # noqa: ANN202
        def stream() -> None:
            pr.reset()
            for k in range(20 + n_stream):
                pr.update(float(t[k]), P[0, k])
                if k >= 20:
                    pr.forecast()

        return stream

    def ref_stream() -> None:
        for _ in range(n_stream):
            reference(ck, X[:1])

    # the reference and the streams take turns, round by round, and each ratio is taken within a round:
    # a burst of load on the shared machine then falls on both sides of it
    fns = {
        "reference": ref_stream,
        "default": streamer(pred),
        "mirror": streamer(Predictor.load(args.model, mirror=True)),
    }
    ens = Predictor.load(ensemble=True) if args.model is None and len(ensemble_model_paths()) > 1 else None
    if ens is not None:
        fns["ensemble"] = streamer(ens)
    times = interleaved_times(fns, args.repeat * 8)
    ref_t = times["reference"]

    def ms(name: str) -> float:
        return float(np.median(times[name])) / n_stream * 1e3

    def ratio(name: str) -> str:
        lo, hi = ratio_spread(ref_t, times[name])
        return f"{median_ratio(ref_t, times[name]):.2f}x (quartiles over {len(ref_t)} rounds {lo:.2f}-{hi:.2f})"

    print(
        f"streaming, one thread: reference {ms('reference'):.2f} ms per forecast, shipped model "
        f"{ms('default'):.2f} ms per update+forecast: {ratio('default')} (target >= 6x)"
    )
    print(f"  (with mirror=True, opt-in: {ms('mirror'):.2f} ms per update+forecast: {ratio('mirror')})")
    if ens is not None:
        k = len(ens.forecaster.members)
        print(
            f"  (the shipped ensemble, opt-in, {k} members: {ms('ensemble'):.2f} ms per update+forecast: "
            f"{ratio('ensemble')})"
        )

    torch.set_num_threads(2)
    # the ceiling: the network alone on 1,024 windows of features (random: its cost does not depend on them),
    # taking its turns with the two above
    _, net_only, xf, vf = network_inputs(args.model)
    mirrored = Predictor.load(args.model, mirror=True)
    bt = interleaved_times(
        {
            "reference": lambda: reference(ck, X),
            "ours": lambda: pred.predict_batch(T, X),
            "mirror": lambda: mirrored.predict_batch(T, X),
            "network": lambda: net_only._network(xf, vf, None),
        },
        args.repeat * 2,
    )
    refb, oursb = float(np.median(bt["reference"])), float(np.median(bt["ours"]))
    lo, hi = ratio_spread(bt["reference"], bt["ours"])
    print(
        f"batch of 1024, two threads: reference {1024 / refb:,.0f} windows/s, shipped model "
        f"{1024 / oursb:,.0f} windows/s: {median_ratio(bt['reference'], bt['ours']):.2f}x "
        f"(quartiles over {len(bt['ours'])} rounds {lo:.2f}-{hi:.2f}; target >= 2x)"
    )
    print(
        f"  (with mirror=True, opt-in: {1024 / float(np.median(bt['mirror'])):,.0f} windows/s: "
        f"{median_ratio(bt['reference'], bt['mirror']):.2f}x)"
    )
    # on a shared two-core machine torch's two-thread run of the reference can be many times slower than
    # its one-thread run: print both, so that the ratio above can be read
    torch.set_num_threads(1)
    b1 = interleaved_times(
        {"reference": lambda: reference(ck, X), "ours": lambda: pred.predict_batch(T, X)}, args.repeat
    )
    refb1 = float(np.median(b1["reference"]))
    print(
        f"  (the reference on one thread: {1024 / refb1:,.0f} windows/s; shipped model "
        f"{median_ratio(b1['reference'], b1['ours']):.2f}x that, the two taking turns)"
    )

    long = simulate_flights(1, duration=100.0, rate=200.0, kinds=("tour",), seed=3).track(
        0, noise_std=0.05, rng=np.random.default_rng(1)
    )
    fe = KalmanFrontEnd()
    tf = median_time(lambda: fe.smooth(long), args.repeat)
    print(f"front end: {len(long)} samples filtered and smoothed in {tf:.3f} s (target <= 0.2 s)")
    network_alone(args.repeat, args.model)
    net = 1024 / float(np.median(bt["network"]))
    lo, hi = ratio_spread(bt["reference"], bt["network"])
    print(
        f"batch ceiling with this network: the network alone (no front end), taking turns with the batch above, "
        f"runs {net:,.0f} windows/s on two threads = {median_ratio(bt['reference'], bt['network']):.2f}x the "
        f"reference's batch throughput (quartiles {lo:.2f}-{hi:.2f}); no front end, however fast, takes "
        f"predict_batch past that"
    )


def network_flops(model) -> float:  # noqa: ANN001
    """Floating-point operations (2 per multiply-add) of one forecast's matrix products."""
    c = model.config
    H, L, Fin, K, T = c.hidden_size, c.num_layers, model.net.gru1.input_size, c.horizon, 21
    enc = T * (Fin * 3 * H + H * 3 * H) + (L - 1) * T * 2 * (H * 3 * H)
    dec = K * (H * 3 * H) + (L - 1) * K * 2 * (H * 3 * H)  # the decoder's first input is zero
    heads = K * H * (3 + (2 if c.uncertainty else 0))
    return 2.0 * (enc + dec + heads)


def network_inputs(path: str | None):  # noqa: ANN201
    """The checkpoint at ``path`` (None: the shipped default), its forecaster, and 1,024 windows of random
    features and start velocities (the network's cost does not depend on their values)."""
    model = load_checkpoint(path or default_model_path())
    rng = np.random.default_rng(4)
    x = rng.normal(size=(1024, 21, model.net.gru1.input_size)).astype(np.float32)
    v0 = rng.normal(size=(1024, 3)).astype(np.float32)
    return model, LearnedForecaster(model), x, v0


def network_alone(repeat: int, path: str | None = None) -> dict[str, float]:
    """Print the network alone by engine, one window and 1,024; return the 1,024-window rates (windows/s)."""
    import tempfile

    import onnxruntime as ort

    model, fc, x, v0 = network_inputs(path)
    rng = np.random.default_rng(4)
    with tempfile.TemporaryDirectory() as tmp:
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        path = export_onnx(model, Path(tmp) / "m.onnx")
        s1 = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        opts2 = ort.SessionOptions()
        opts2.intra_op_num_threads = 2
        s2 = ort.InferenceSession(str(path), opts2, providers=["CPUExecutionProvider"])

    def torch_run(xb, vb):  # noqa: ANN001, ANN202
        with torch.no_grad():
            return displacements(model, torch.as_tensor(xb), torch.as_tensor(vb))

    print("network alone (features -> displacements), median:")
    torch.set_num_threads(1)
    one = {
        "compiled (default)": lambda: fc._network(x[:1], v0[:1], None),
        "onnxruntime": lambda: s1.run(None, {"features": x[:1], "v0": v0[:1]}),
        "torch": lambda: torch_run(x[:1], v0[:1]),
    }
    for name, fn in one.items():
        print(f"  one window, one thread, {name:>18}: {median_time(fn, repeat * 40) * 1e6:8.1f} us")
    torch.set_num_threads(2)
    flops = network_flops(model)
    batch = {
        "compiled (default)": lambda: fc._network(x, v0, None),
        "onnxruntime": lambda: s2.run(None, {"features": x, "v0": v0}),
        "torch": lambda: torch_run(x, v0),
    }
    rates = {}
    for name, fn in batch.items():
        rates[name] = 1024 / median_time(fn, repeat)
        print(f"  1,024 windows, two threads, {name:>18}: {rates[name]:10,.0f} windows/s")
    torch.set_num_threads(1)
    a = rng.normal(size=(1024, 1024)).astype(np.float32)
    # NumPy's float32 product, taking turns with the compiled network (load falls on both alike)
    gt = interleaved_times({"gemm": lambda: a @ a, "network": batch["compiled (default)"]}, repeat)
    gemm = 2 * 1024**3 / float(np.median(gt["gemm"]))
    at_gemm = gemm / flops
    share = median_ratio(gt["gemm"], gt["network"]) * (1024 * flops) / (2 * 1024**3)  # its FLOP rate / NumPy's
    print(
        f"  compute reference: {flops / 1e6:.2f} MFLOP per forecast; NumPy's float32 1024x1024 product here "
        f"{gemm / 1e9:.0f} GFLOP/s -> {at_gemm:,.0f} forecasts/s at that rate; the compiled network, taking turns "
        f"with it, reaches {share:.0%} of it"
        + (
            " (over 100%: one large product timed alone is no bound for kernels that keep the small weights in cache)"
            if share > 1
            else ""
        )
    )
    return rates


if __name__ == "__main__":
    main()
