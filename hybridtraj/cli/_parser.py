"""The parser of the command line: its commands, their options, and each option's type and default."""

from __future__ import annotations

import argparse

from ..predictor import METHODS
from ._args import (
    _finite_non_negative,
    _fraction,
    _integer_arg,
    _kinds,
    _methods_arg,
    _positive_int,
    _positive_number,
    _seed,
    _share,
    _unit_interval,
)
from ._evaluate import PREDICT_COLUMNS, _cmd_compare, _cmd_demo, _cmd_predict
from ._learn import _cmd_export, _cmd_grid, _cmd_simulate, _cmd_train


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hybridtraj", description="Drone trajectory forecasts and comparisons.")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp: argparse.ArgumentParser, plot_default: str | None) -> None:
        sp.add_argument(
            "--methods",
            type=_methods_arg,
            default=None,
            help="comma-separated methods (default: cv,ca,ct,poly,quadrotor,default where available; default+mirror "
            "and ensemble only when named)",
        )
        sp.add_argument(
            "--noise",
            type=_finite_non_negative,
            default=0.05,
            help="standard deviation of the Gaussian noise added to the inputs (m; default 0.05)",
        )
        sp.add_argument("--seed", type=_seed, default=0)
        sp.add_argument("--json", default=None, help="write the figures as JSON here")
        sp.add_argument(
            "--plot",
            default=plot_default,
            help="write figures (PNG/PDF/SVG by the suffix): PATH gets the longest flight's busiest 12 s in 3-D "
            "with forecasts and the error against horizon; PATH with _time before the suffix (out.png -> "
            "out_time.png) gets that flight's 1 s error of every method and its true speed against time"
            + (f" (default {plot_default})" if plot_default else " (default: no figures)"),
        )

    d = sub.add_parser("demo", help="compare the forecasters on flights the package simulates")
    d.add_argument("--flights", type=_positive_int, default=2, help="flights of each kind (default 2)")
    common(d, "hybridtraj_demo.png")
    d.set_defaults(func=_cmd_demo)

    c = sub.add_parser("compare", help="the evaluation protocol on recorded logs (ULog, ROS bags, CSV, TUM, EuRoC)")
    c.add_argument("logs", nargs="+", help="log files or ROS 2 bag directories")
    c.add_argument(
        "--topic",
        action="append",
        default=None,
        help="topic of the bags, and/or (given again) vehicle_local_position or vehicle_odometry for ULog files",
    )
    c.add_argument(
        "--stride", type=_positive_int, default=1, help="grid samples between windows (default 1: every window)"
    )
    _time_scale_option(c)
    _index_option(c)
    _keep_resets_option(c)
    common(c, None)
    c.set_defaults(func=_cmd_compare)

    pr = sub.add_parser("predict", help="a forecast at every sample of a log, streaming, written as CSV")
    pr.add_argument("log", help="log file or ROS 2 bag directory")
    pr.add_argument(
        "--out",
        required=True,
        help="CSV to write: " + ",".join(PREDICT_COLUMNS) + " (sxx, syy, szz: the position variances, m^2)",
    )
    pr.add_argument("--method", default="cv", choices=METHODS, help="forecaster (default: cv)")
    pr.add_argument("--topic", default=None, help="ULog topic or bag topic to read (ULog files and bags only)")
    _time_scale_option(pr)
    _index_option(pr)
    _keep_resets_option(pr)
    pr.set_defaults(func=_cmd_predict)

    s = sub.add_parser("simulate", help="write simulated flights to a .npz file")
    s.add_argument("--flights", type=_positive_int, default=5000, help="flights to simulate (default 5000)")
    s.add_argument(
        "--duration", type=_positive_number, default=60.0, help="seconds per flight (3 at least; default 60)"
    )
    s.add_argument("--rate", type=_positive_number, default=100.0, help="Hz (a multiple of 10; default 100)")
    s.add_argument("--seed", type=_seed, default=0)
    s.add_argument(
        "--vehicle",
        default=None,
        choices=["quadrotor", "pointmass"],
        help="what flies the references (default quadrotor)",
    )
    _kinds_option(s)
    s.add_argument("--ideal", action="store_true", help="write the ideal curves, not flown ones")
    s.add_argument("--out", required=True)
    s.set_defaults(func=_cmd_simulate)

    t = sub.add_parser("train", help="train a learned forecaster on simulated flights")
    t.add_argument("--out", required=True, help="checkpoint to write (.npz)")
    t.add_argument("--record", default=None, help="JSON record of configuration, data and metrics")
    t.add_argument(
        "--data",
        default=None,
        help="flights written by `hybridtraj simulate` (default: simulate; the file's float32 truth makes "
        "windows within micrometres of, not bit for bit, those of the same seed simulated here)",
    )
    t.add_argument("--flights", type=_positive_int, default=None, help="flights to simulate (default 5000)")
    t.add_argument("--stride", type=_positive_int, default=5, help="grid samples between training windows")
    t.add_argument(
        "--features", default="vel+acc+levels", choices=["vel", "pos", "vel+acc", "vel+acc+levels", "bank", "raw"]
    )
    t.add_argument("--hidden", type=_positive_int, default=64)
    t.add_argument("--layers", type=_positive_int, default=2)
    t.add_argument("--cell", default="gru", choices=["gru", "lstm"])
    t.add_argument("--bidirectional", action="store_true")
    t.add_argument("--absolute", action="store_true", help="predict absolute velocities, not residuals")
    t.add_argument(
        "--baseline",
        choices=["cv", "ct", "quadrotor"],
        help="what the residuals correct (default cv; not with --absolute)",
    )
    t.add_argument("--normalisation", default="white", choices=["white", "max"])
    t.add_argument(
        "--epochs", type=_positive_int, default=200, help="most epochs (early stopping may end sooner; default 200)"
    )
    t.add_argument("--batch-size", type=_positive_int, default=256)
    t.add_argument("--max-minutes", type=_positive_number, default=None)
    _threads_option(t)
    t.add_argument(
        "--anneal-at",
        type=_fraction,
        default=None,
        help="with --max-minutes: after this share of the budget, the learning rate drops by StepLR's gamma",
    )
    t.add_argument(
        "--anneal-epoch",
        type=_positive_int,
        default=None,
        help="the same drop after this many epochs: with --epochs, replays a timed run from its record "
        "(annealed_after_epoch, and the number of epochs in its history)",
    )
    t.add_argument(
        "--ema",
        type=_fraction,
        default=None,
        help="keep an exponential moving average of the weights with this decay per step (e.g. 0.9998), "
        "and validate, keep and return it",
    )
    t.add_argument(
        "--teachers",
        type=lambda s: [p for p in s.split(",") if p],
        default=None,
        metavar="A.npz,B.npz|ensemble",
        help="checkpoints whose mean forecast enters the training targets (distillation; 'ensemble': the "
        "shipped ensemble's members); needs --distill",
    )
    t.add_argument(
        "--distill",
        type=_unit_interval,
        default=0.0,
        metavar="W",
        help="with --teachers: the weight in [0, 1) of the teachers' mean forecast in every training target "
        "(the truth has 1 - W; default 0)",
    )
    t.add_argument(
        "--init",
        default=None,
        metavar="CKPT|default",
        help="fine-tune this checkpoint ('default': the shipped default) instead of training from scratch; "
        "give the options it was trained with (its record's config), and usually a lower --lr",
    )
    t.add_argument("--lr", type=_positive_number, default=1e-3, help="Adam's learning rate (default 1e-3)")
    t.add_argument(
        "--frame",
        default="world",
        choices=["world", "heading"],
        help="axes of the features: the world's, or each history's heading (yaw of its last velocity)",
    )
    t.add_argument("--dropout", type=_unit_interval, default=0.5, help="between stacked layers (the paper: 0.5)")
    t.add_argument(
        "--offset",
        action="store_true",
        help="a head that corrects the filtered start position (runs on the torch engine, not the fused pass)",
    )
    t.add_argument(
        "--stamp-errors",
        type=_share,
        default=0.0,
        metavar="SHARE",
        help="share of the flights whose input samples carry time-stamp errors (logged late or early: up to "
        "30-80 ms on 10-40%% of their samples; 0 to 1, default 0)",
    )
    t.add_argument("--seed", type=_seed, default=0)
    t.add_argument("--quiet", action="store_true")
    t.add_argument("--ideal", action="store_true", help="train on the ideal curves, not the flown ones")
    t.add_argument(
        "--vehicle",
        default=None,
        choices=["quadrotor", "pointmass", "mixed"],
        help="what flies the references (default quadrotor; mixed: half the flights each)",
    )
    _kinds_option(t)
    t.set_defaults(func=_cmd_train)

    g = sub.add_parser("grid", help="train the VECTOR paper's 24 configurations (hours on a CPU)")
    g.add_argument("--out", required=True, help="folder for checkpoints and grid.json")
    g.add_argument("--flights", type=_positive_int, default=5000, help="flights to simulate (default 5000)")
    g.add_argument("--epochs", type=_positive_int, default=200, help="most epochs per configuration (default 200)")
    g.add_argument("--max-minutes", type=_positive_number, default=None, help="per configuration")
    g.add_argument("--seed", type=_seed, default=0)
    _threads_option(g)
    g.add_argument("--quiet", action="store_true")
    g.set_defaults(func=_cmd_grid)

    x = sub.add_parser("export", help="write a learned model as ONNX")
    x.add_argument("--onnx", required=True, help="the .onnx file to write")
    x.add_argument("--model", default=None, help="checkpoint (default: the shipped model)")
    x.set_defaults(func=_cmd_export)
    return p


def _time_scale_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--time-scale",
        type=_positive_number,
        default=1.0,
        help="seconds per unit of the time column of CSV and TUM logs (1e-9: nanoseconds; default 1)",
    )


def _index_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--index",
        type=_integer_arg(0, "a non-negative integer"),
        default=None,
        help="which pose of a bag's geometry_msgs/msg/PoseArray topic to read (one target of several; from 0)",
    )


def _keep_resets_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--keep-resets",
        action="store_true",
        help="read PX4 ULog estimates as logged, with the jumps of EKF2's position resets (default: undone)",
    )


def _kinds_option(parser: argparse.ArgumentParser) -> None:
    from ..synth.flights import KINDS

    parser.add_argument(
        "--kinds",
        type=_kinds,
        default=None,
        help=f"reference shapes, comma-separated; a kind listed twice gets two shares (default: {','.join(KINDS)})",
    )


def _threads_option(parser: argparse.ArgumentParser) -> None:
    """``--threads`` of the commands that train (train, grid): None leaves TrainConfig's default."""
    parser.add_argument("--threads", type=_positive_int, default=None, help="CPU threads torch trains with (default 2)")
