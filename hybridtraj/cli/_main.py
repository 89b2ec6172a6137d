"""The entry point: parse the command line, check the outputs, run the command, and turn the library's errors
and warnings into one line that names the command. Exit status: 0 success; 1 the work failed (a log that
cannot be read or used, an output that cannot be written); 2 a command line that does not fit (argparse's own
refusals, options that clash, values the library refuses)."""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

from ..exceptions import ModelNotAvailableError, TrainingDivergedError, ValidationError
from ._outputs import _check_distinct, _check_not_an_input, _check_output, _make_folder, _outputs, _remove_empty
from ._parser import _parser

#: The package's folder: a warning raised from a file under it is the library's own.
_PACKAGE = Path(__file__).resolve().parent.parent


def _warning_printer(command: str) -> Callable[..., None]:
    """``warnings.showwarning`` for a command: the library's own warnings (a log's invalid samples, a
    repaired time stamp) as one line that names the command, not Python's file, line and source line;
    any other warning as Python shows it."""
    default = warnings.showwarning

    def show(message: Warning | str, category: type[Warning], filename: str, lineno: int, *rest: object) -> None:
        try:  # the library's own: a UserWarning it raised (not numpy's RuntimeWarning, nor a deprecation)
            ours = issubclass(category, UserWarning) and Path(filename).resolve().is_relative_to(_PACKAGE)
        except (OSError, ValueError, TypeError):
            ours = False
        if ours:
            print(f"hybridtraj {command}: warning: {message}", file=sys.stderr)
        else:
            default(message, category, filename, lineno, *rest)  # type: ignore[arg-type]

    return show


def main(argv: Sequence[str] | None = None, *, plain_warnings: bool | None = None) -> int:
    """Entry point of the console script: the command in ``argv`` (None: the command line's own).

    ``plain_warnings``: print the library's warnings as one line that names the command (None: when
    ``argv`` is None, i.e. run as the console script; a caller that passes ``argv`` keeps Python's
    warnings machinery, e.g. to catch them)."""
    args = _parser().parse_args(argv)
    plain = argv is None if plain_warnings is None else plain_warnings
    if not plain:
        return _run(args)
    with warnings.catch_warnings():
        warnings.showwarning = _warning_printer(args.command)
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    """Run the parsed command: its outputs checked first, the library's errors as a message.

    Every output is checked before any folder is created, and the folders created for the outputs are
    removed again, where they are still empty, when the command ends without success (refused for options
    that do not fit, a log that cannot be read, a failed run): a refusal leaves nothing behind."""
    made: list[Path] = []
    status = 1
    try:
        # outputs that cannot be written are refused before the work, not after it
        outputs = _outputs(args)
        for output in outputs:
            _check_output(output)
        _check_not_an_input(args, outputs)
        _check_distinct(args, outputs)
        for output in outputs:
            _make_folder(output, made)
        status = int(args.func(args))
    except (ValidationError, ModelNotAvailableError) as exc:  # the library's own errors: a message, not a traceback
        print(f"hybridtraj {args.command}: {exc}", file=sys.stderr)
        status = 2
    except TrainingDivergedError as exc:  # the work failed (its arguments passed their checks): status 1
        print(f"hybridtraj {args.command}: {exc}", file=sys.stderr)
        status = 1
    except OSError as exc:  # an output that could not be written after all (a full disk, a dangling link): status 1
        print(f"hybridtraj {args.command}: {exc}", file=sys.stderr)
        status = 1
    finally:  # also where the command ends by SystemExit (a usage error, a log that cannot be read) or Ctrl-C
        if status != 0:
            _remove_empty(made)
    return status
