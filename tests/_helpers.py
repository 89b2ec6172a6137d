"""Small helpers shared by the tests."""

from __future__ import annotations

import pathlib


class Touch:
    """Unpickling this object creates ``marker``: a stand-in for a hostile payload."""

    def __init__(self, marker: pathlib.Path) -> None:
        self.marker = marker

    def __reduce__(self):  # noqa: ANN204
        return (pathlib.Path.touch, (self.marker,))


def tiny_learned_model(t, p, seed: int = 0, **kw):  # noqa: ANN001, ANN201
    """A small GRU model (12 x 2 by default; ``kw`` overrides the ModelConfig) with a non-trivial output
    layer, so that comparisons between engines or paths can fail, normalised on the features of the
    histories t (B, N), p (B, N, 3)."""
    import torch

    from hybridtraj.estimators import KalmanFrontEnd
    from hybridtraj.learned import LearnedModel, ModelConfig, Normalizer
    from hybridtraj.learned.features import window_features

    torch.manual_seed(seed)
    cfg = ModelConfig(**{"hidden_size": 12, "num_layers": 2, "features": "vel+acc+levels", **kw})
    net = cfg.build()
    torch.nn.init.normal_(net.fc.weight, std=0.3)
    torch.nn.init.normal_(net.fc.bias, std=0.3)
    x = window_features(KalmanFrontEnd(), t - t[:, -1:], p - p[:, -1:], cfg.features).x
    return LearnedModel(cfg, Normalizer.fit(x, cfg.normalisation), 1.3, net.eval(), 1.2)


def npz_arrays(path):  # noqa: ANN001, ANN201
    """Every array of the ``.npz`` file at ``path``, read by numpy (no pickle)."""
    import numpy as np

    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def per_step_coverage(fc, flights, sigma: float):  # noqa: ANN001, ANN201
    """The share of windows whose truth lies in the forecaster's 95% ellipsoid at each step, (H,), the mean over
    the families of ``flights`` (recorded flights' paths, or (family, Track) pairs; windows every 5th grid
    sample, noise seeded i for the i-th flight, as ``evaluate`` draws it); every covariance is checked symmetric
    and positive definite on the way."""
    import numpy as np

    from hybridtraj.evaluation import InputCorruption, flight_family, flight_windows, load_flight
    from hybridtraj.metrics import CHI2_3DOF_95

    inside: dict[str, list[np.ndarray]] = {}
    for i, flight in enumerate(flights):
        family, track = flight if isinstance(flight, tuple) else (flight_family(flight), load_flight(flight))
        cw = flight_windows(track, InputCorruption(noise_std=sigma), seed=i, stride=5)[1]
        if not len(cw):
            continue
        f = fc.predict(cw.hist_t, cw.hist_p, cw.fut_t)
        C = f.position_cov
        assert np.allclose(C, np.swapaxes(C, -1, -2), rtol=0, atol=1e-12)
        assert np.linalg.eigvalsh(C).min() > 0
        e = f.positions - cw.fut_p
        m2 = np.einsum("whi,whi->wh", e, np.linalg.solve(C, e[..., None])[..., 0])
        inside.setdefault(family, []).append(m2 <= CHI2_3DOF_95)
    return np.mean([np.concatenate(v).mean(axis=0) for v in inside.values()], axis=0)
