"""How often the quadrotor forecaster's fit does not converge on the recorded dev flights (../shared/data/flights).

For input noise 0, 0.05 and 0.2 m, the protocol's windows (``evaluate``'s own inputs, :func:`flight_windows`)
are fitted by ``QuadrotorForecaster.fit``; a history whose fit IPOPT did not converge (its iteration limit) is
forecast from the front end's state instead (``solutions`` holds None; the forecaster warns once). Prints the
share per noise level and per family.

    python benchmarks/quadrotor_convergence.py [--flights DIR] [--stride 20]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, positive_int  # noqa: E402
from _dev import DEV_FLIGHTS, dev_flights  # noqa: E402

from hybridtraj.evaluation import InputCorruption, flight_windows  # noqa: E402
from hybridtraj.physics import QuadrotorForecaster  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--flights", default=str(DEV_FLIGHTS))
    ap.add_argument("--stride", type=positive_int, default=20, help="grid samples between windows (default 20)")
    args = ap.parse_args()
    flights = dev_flights(args.flights)
    for sigma in (0.0, 0.05, 0.2):
        t0 = time.time()
        failed: dict[str, list[int]] = {}
        for i, (family, track) in enumerate(flights):
            _, noisy = flight_windows(track, InputCorruption(noise_std=sigma), seed=i, stride=args.stride)
            if len(noisy) == 0:
                continue
            t, p = noisy.hist_t, noisy.hist_p
            fc = QuadrotorForecaster()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # counted here instead
                sols = fc.fit(t - t[:, -1:], p - p[:, -1:, :]).solutions
            n = failed.setdefault(family, [0, 0])
            n[0] += sum(s is None for s in sols)
            n[1] += len(sols)
        bad, total = sum(v[0] for v in failed.values()), sum(v[1] for v in failed.values())
        per = ", ".join(f"{k} {v[0]}/{v[1]}" for k, v in failed.items())
        print(
            f"noise {sigma:g} m: {bad} of {total} fits did not converge ({100 * bad / max(total, 1):.1f}%): {per} "
            f"({time.time() - t0:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
