"""Readers that turn log files into :class:`~hybridtraj.types.Track` objects."""

from .csv import read_csv

__all__ = ["read_csv"]
