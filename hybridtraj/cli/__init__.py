"""The ``hybridtraj`` command line.

hybridtraj demo                     forecasts on flights the package simulates: table and plot
hybridtraj compare LOG ...          the evaluation protocol on recorded logs (ULog, ROS bags, CSV, TUM, EuRoC)
hybridtraj predict LOG --out F.csv  a forecast at every sample of a log, streaming, as a node would
hybridtraj simulate --out F.npz     simulated training flights, reproducible from a seed
hybridtraj train --out M.npz        train a learned forecaster on simulated flights
hybridtraj grid --out DIR           the VECTOR paper's 24 training configurations
hybridtraj export --onnx M.onnx     a learned model as ONNX

Exit status: 0 success; 1 the work failed (a log that cannot be read or used, an output that cannot be
written); 2 a command line that does not fit.

The modules, one concept each: ``_args`` (argument types and the refusal of options that clash),
``_outputs`` (output paths checked before the work), ``_logs`` (logs read as tracks), ``_evaluate`` (demo,
compare, predict), ``_learn`` (simulate, train, grid, export), ``_parser`` (the commands and their options),
``_main`` (the entry point). Each name is looked up in the module that defines it: a test that replaces one
patches it there (``hybridtraj.cli._evaluate._available_methods``), not here.
"""

from __future__ import annotations

# the private names tests and benchmarks import from hybridtraj.cli (benchmarks/_args.py: _integer_arg)
from ._args import _integer_arg as _integer_arg
from ._evaluate import PREDICT_COLUMNS
from ._logs import _families as _families
from ._logs import _load_logs as _load_logs
from ._main import _run as _run
from ._main import _warning_printer as _warning_printer
from ._main import main
from ._parser import _parser as _parser

__all__ = ["PREDICT_COLUMNS", "main"]
