"""Small helpers shared by the tests."""

from __future__ import annotations

import pathlib


class Touch:
    """Unpickling this object creates ``marker``: a stand-in for a hostile payload."""

    def __init__(self, marker: pathlib.Path) -> None:
        self.marker = marker

    def __reduce__(self):  # noqa: ANN204
        return (pathlib.Path.touch, (self.marker,))
