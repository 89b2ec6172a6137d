"""Real-time figures of the issue on performance, as ratios against the reference measured in the same process:
the published VECTOR 64x2 velocity model run its authors' way (finite differences, the GRU in torch, Euler steps).

- streaming: the shipped model's ``update(t, p)`` + ``forecast()`` per new sample vs the reference's cost per
  forecast, one thread (target: 6x faster); the same for the opt-in mirror average and shipped ensemble;
- batch: ``predict_batch`` of 1,024 windows, front end included, vs the reference's throughput, two threads
  (target: 2x);
- front end: a 20,000-sample flight filtered and smoothed (target: at most 0.2 s);
- the network alone, by engine (the compiled default, onnxruntime on the exported graph, torch), for one
  window and for 1,024, and how close the batch comes to the compute bound: the network's multiply-adds
  per forecast counted from its shapes against NumPy's float32 matrix product measured here.

    python benchmarks/realtime.py [--vector ../shared/data/vector/sim/vel_white_64x2.pth] [--repeat 5] [--model M.npz]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _timing import median_time  # noqa: E402

from hybridtraj import Predictor  # noqa: E402
from hybridtraj._paths import ensemble_model_paths  # noqa: E402
from hybridtraj.estimators import KalmanFrontEnd  # noqa: E402
from hybridtraj.learned import LearnedForecaster, default_model_path, load_checkpoint, load_vector  # noqa: E402
from hybridtraj.learned.export import export_onnx  # noqa: E402
from hybridtraj.learned.model import displacements  # noqa: E402
from hybridtraj.synth import simulate_flights  # noqa: E402

DEFAULT_VECTOR = Path(__file__).resolve().parents[2] / "shared" / "data" / "vector" / "sim" / "vel_white_64x2.pth"


def reference(ck, hist: np.ndarray) -> np.ndarray:  # noqa: ANN001
    """The authors' pipeline on histories (B, 21, 3) already on the 0.1 s grid."""
    v = np.diff(hist, axis=1) / 0.1
    v = np.concatenate([v, v[:, -1:]], axis=1)
    x = (v - ck.stats["input_mean"]) @ ck.stats["L_matrix"].T
    with torch.no_grad():
        y, _ = ck.net(torch.as_tensor(x, dtype=torch.float32))
    vel = y.numpy() @ np.linalg.inv(ck.stats["L_matrix"].T) + ck.stats["input_mean"]
    return hist[:, -1:] + np.cumsum(vel * 0.1, axis=1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--vector", default=str(DEFAULT_VECTOR))
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--model", default=None, help="checkpoint to time in place of the shipped model")
    args = ap.parse_args()
    if not Path(args.vector).is_file():
        sys.exit(f"the reference checkpoint {args.vector} is missing")
    ck = load_vector(args.vector)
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
    ref1 = median_time(lambda: reference(ck, X[:1]), args.repeat * 20)

    def per_update(pr: Predictor) -> float:
        """Median cost of update + forecast over 40 samples of a stream (after 20 to fill it)."""

        def stream() -> None:
            pr.reset()
            for k in range(60):
                pr.update(float(t[k]), P[0, k])
                if k >= 20:
                    pr.forecast()

        return median_time(stream, args.repeat * 4) / 40

    ours1 = per_update(pred)
    print(
        f"streaming, one thread: reference {ref1 * 1e3:.2f} ms per forecast, shipped model "
        f"{ours1 * 1e3:.2f} ms per update+forecast: {ref1 / ours1:.2f}x (target >= 6x)"
    )
    oursm = per_update(Predictor.load(args.model, mirror=True))
    print(f"  (with mirror=True, opt-in: {oursm * 1e3:.2f} ms per update+forecast: {ref1 / oursm:.2f}x)")
    if args.model is None and len(ensemble_model_paths()) > 1:
        ens = Predictor.load(ensemble=True)
        ourse = per_update(ens)
        k = len(ens.forecaster.members)
        print(
            f"  (the shipped ensemble, opt-in, {k} members: {ourse * 1e3:.2f} ms per update+forecast: "
            f"{ref1 / ourse:.2f}x)"
        )

    torch.set_num_threads(2)
    refb = median_time(lambda: reference(ck, X), args.repeat)
    oursb = median_time(lambda: pred.predict_batch(T, X), args.repeat)
    print(
        f"batch of 1024, two threads: reference {1024 / refb:,.0f} windows/s, shipped model "
        f"{1024 / oursb:,.0f} windows/s: {refb / oursb:.2f}x (target >= 2x)"
    )
    # on a shared two-core machine torch's two-thread run of the reference can be many times slower than
    # its one-thread run: print both, so that the ratio above can be read
    torch.set_num_threads(1)
    refb1 = median_time(lambda: reference(ck, X), args.repeat)
    print(f"  (the reference on one thread: {1024 / refb1:,.0f} windows/s; shipped model {refb1 / oursb:.2f}x that)")

    long = simulate_flights(1, duration=100.0, rate=200.0, kinds=("tour",), seed=3).track(
        0, noise_std=0.05, rng=np.random.default_rng(1)
    )
    fe = KalmanFrontEnd()
    tf = median_time(lambda: fe.smooth(long), args.repeat)
    print(f"front end: {len(long)} samples filtered and smoothed in {tf:.3f} s (target <= 0.2 s)")
    rates = network_alone(args.repeat, args.model)
    net = rates["compiled (default)"]
    print(
        f"batch ceiling with this network: the network alone (no front end) runs {net:,.0f} windows/s on two "
        f"threads = {net * refb / 1024:.2f}x the reference's batch throughput above; no front end, however fast, "
        f"takes predict_batch past that"
    )


def network_flops(model) -> float:  # noqa: ANN001
    """Floating-point operations (2 per multiply-add) of one forecast's matrix products."""
    c = model.config
    H, L, Fin, K, T = c.hidden_size, c.num_layers, model.net.gru1.input_size, c.horizon, 21
    enc = T * (Fin * 3 * H + H * 3 * H) + (L - 1) * T * 2 * (H * 3 * H)
    dec = K * (H * 3 * H) + (L - 1) * K * 2 * (H * 3 * H)  # the decoder's first input is zero
    heads = K * H * (3 + (2 if c.uncertainty else 0))
    return 2.0 * (enc + dec + heads)


def network_alone(repeat: int, path: str | None = None) -> dict[str, float]:
    """Print the network alone by engine, one window and 1,024; return the 1,024-window rates (windows/s)."""
    import tempfile

    import onnxruntime as ort

    model = load_checkpoint(path or default_model_path())
    fc = LearnedForecaster(model)
    rng = np.random.default_rng(4)
    F = model.net.gru1.input_size
    x = rng.normal(size=(1024, 21, F)).astype(np.float32)
    v0 = rng.normal(size=(1024, 3)).astype(np.float32)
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
    gemm = 2 * 1024**3 / median_time(lambda: a @ a, repeat)
    bound = gemm / flops
    best = max(rates.values())
    print(
        f"  compute bound: {flops / 1e6:.2f} MFLOP per forecast; NumPy float32 matmul here {gemm / 1e9:.0f} GFLOP/s "
        f"-> {bound:,.0f} forecasts/s; the compiled network reaches {rates['compiled (default)'] / bound:.0%} of it "
        f"(best engine {best / bound:.0%})"
    )
    return rates


if __name__ == "__main__":
    main()
