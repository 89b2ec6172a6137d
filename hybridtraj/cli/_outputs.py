"""The outputs a command writes, checked before the work: a path that cannot be written is refused (status 1),
and one that names a file the command reads (status 2), before anything is created; the folders a command
creates for its outputs are removed again when it ends without success and they are still empty."""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from .._paths import same_file


@dataclass(frozen=True)
class _Output:
    """One output of a command: its ``path``, the ``option`` that named it (as the messages say it), whether it
    is a ``folder`` (``grid --out``) or a file, and whether it is a ``plot`` (its suffix must be one matplotlib
    writes)."""

    path: str
    option: str
    folder: bool = False
    plot: bool = False


def _outputs(args: argparse.Namespace) -> list[_Output]:
    """The outputs that the parsed command ``args`` names (the second figure of ``--plot`` among them)."""
    out: list[_Output] = []
    if (json := getattr(args, "json", None)) is not None:
        out.append(_Output(json, "--json"))
    if (plot := getattr(args, "plot", None)) is not None:
        out.append(_Output(plot, "--plot", plot=True))
        if plot:  # and the companion figure beside it (out.png -> out_time.png)
            out.append(_Output(str(_time_figure(plot)), f"--plot {plot}: its second figure,"))
    for name in ("out", "record", "onnx"):
        if (path := getattr(args, name, None)) is not None:
            out.append(_Output(path, f"--{name}", folder=name == "out" and args.command == "grid"))
    return out


def _inputs(args: argparse.Namespace) -> list[tuple[str, str]]:
    """The files the parsed command ``args`` reads, each with the option that names it: an output may not
    name one of them (it would be overwritten)."""
    named: list[tuple[str, str]] = []
    if args.command == "compare":
        named += [("the log", p) for p in args.logs]
    elif args.command == "predict":
        named.append(("the log", args.log))
    elif args.command == "train":
        if args.data is not None:
            named.append(("the flights file (--data)", args.data))
        named += [("a teacher (--teachers)", p) for p in args.teachers or () if p != "ensemble"]
    elif args.command == "export":
        from .._paths import default_model_path

        named.append(("the checkpoint (--model)", args.model or str(default_model_path())))
    return named


def _check_not_an_input(args: argparse.Namespace, outputs: list[_Output]) -> None:
    """Refuse (status 2) an output file that names one of the command's inputs: ``predict LOG --out LOG``
    replaced the log by its forecasts, ``compare LOG --json LOG`` by the figures."""
    inputs = _inputs(args)
    for output in outputs:
        if output.folder or not output.path:
            continue
        for what, path in inputs:
            if same_file(output.path, path):
                print(
                    f"hybridtraj {args.command}: {output.option} {output.path}: expected a file other than "
                    f"{what} the command reads ({path}), which it would overwrite",
                    file=sys.stderr,
                )
                raise SystemExit(2)


def _check_distinct(args: argparse.Namespace, outputs: list[_Output]) -> None:
    """Refuse (status 2) two outputs that name one file: ``compare --json a.png --plot a.png`` wrote the
    figure over the table, ``train --out m.npz --record m.npz`` the record over the model (the second figure
    of ``--plot`` counts: ``--plot a.png --json a_time.png``)."""
    files = [o for o in outputs if not o.folder and o.path]
    for i, first in enumerate(files):
        for second in files[i + 1 :]:
            if same_file(first.path, second.path):
                print(
                    f"hybridtraj {args.command}: {second.option} {second.path}: expected a file other than "
                    f"{first.option} {first.path}, which the command also writes",
                    file=sys.stderr,
                )
                raise SystemExit(2)


def _check_output(output: _Output) -> None:
    """Refuse, creating nothing, an output that cannot be written: an empty path, a directory where a file is
    wanted (or a file where a folder is), a name the file system refuses, a plot format matplotlib does not
    write."""
    path, option, folder = output.path, output.option, output.folder
    if not path:  # Path("") is the current folder: "got a directory" would mislead
        raise SystemExit(
            f"hybridtraj: {option}: expected a {'folder' if folder else 'file to write'}; got an empty path"
        )
    p = Path(path)
    try:
        is_dir, exists = p.is_dir(), p.exists()
    except OSError as exc:  # a name the file system refuses (too long, ...): said as the other refusals are
        raise SystemExit(f"hybridtraj: {option} {path}: cannot be written ({exc.strerror})") from None
    if not folder and is_dir:
        raise SystemExit(f"hybridtraj: {option} {path}: expected a file to write; got a directory")
    if folder and exists and not is_dir:
        raise SystemExit(f"hybridtraj: {option} {path}: expected a folder; got a file")
    if output.plot and p.suffix:
        from matplotlib.backend_bases import FigureCanvasBase

        kinds = FigureCanvasBase.get_supported_filetypes()
        if p.suffix[1:].lower() not in kinds:
            raise SystemExit(
                f"hybridtraj: {option} {path}: expected a suffix matplotlib writes ({', '.join(sorted(kinds))}); "
                f"got {p.suffix!r}"
            )
        if p.suffix[1:].lower() == "pgf":  # matplotlib lists it, but writes it only through a TeX system
            import shutil

            import matplotlib

            tex = matplotlib.rcParams["pgf.texsystem"]
            if shutil.which(tex) is None:
                raise SystemExit(f"hybridtraj: {option} {path}: a .pgf figure needs {tex}, which is not installed")


def _make_folder(output: _Output, made: list[Path]) -> None:
    """Create the folder ``output`` is written in (the folder itself for a folder), adding to ``made`` the
    folders this created (none, where it was there); refuse one that cannot be created or written."""
    p = Path(output.path)
    parent = p if output.folder else p.parent
    missing: list[Path] = []
    q = parent
    while not os.path.lexists(q) and q != q.parent:
        missing.append(q)
        q = q.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SystemExit(
            f"hybridtraj: {output.option} {output.path}: cannot create {str(parent)!r} ({exc.strerror})"
        ) from None
    finally:  # of the folders that were missing, those there now are this call's (also where it failed)
        made.extend(d for d in missing if d.is_dir())
    if not os.access(parent, os.W_OK):
        raise SystemExit(f"hybridtraj: {output.option} {output.path}: {str(parent)!r} is not writable")


def _remove_empty(folders: list[Path]) -> None:
    """Remove those of ``folders`` (created by :func:`_make_folder`) that are empty, the deepest first."""
    for d in sorted(folders, key=lambda d: len(d.absolute().parts), reverse=True):
        try:
            d.rmdir()
        except OSError:  # something was written there (or it went): it stays
            pass


def _time_figure(plot: str) -> Path:
    """Where ``--plot PATH`` writes its second figure (plotting's name for it, ``.png`` added to a bare name as
    plotting saves one)."""
    from ..plotting import time_figure_path

    p = time_figure_path(plot)
    return p if p.suffix else p.with_name(p.name + ".png")
