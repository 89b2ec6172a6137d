"""The VECTOR encoder-decoder, as a plain ``nn.Module`` (no training logic inside).

An encoder RNN reads the 2 s history (one feature vector per 0.1 s step); a decoder RNN of the same
size runs for the horizon's steps on a fixed all-zero input, starting from the encoder's final state;
a linear head maps each decoder output to three numbers (a velocity, or a velocity residual on a
physical baseline). The parameter names ``gru1.*`` (encoder), ``gru2.*`` (decoder) and ``fc.*`` (head)
are those of the published checkpoints, so those load unchanged; their names and shapes are tabulated
without torch by :meth:`~hybridtraj.learned.model.ModelConfig.parameter_shapes` (checkpoints are checked
against it), which must follow any change of the layers here.

Options beyond the paper: the cell (GRU by default, LSTM), a bidirectional encoder (its two final
states are summed per layer to seed the unidirectional decoder), any number of input features, and
an uncertainty head ``var_head`` giving the log-variance of the horizontal and vertical position
error at every step, and an ``offset_head`` reading the encoder's final top-layer state: a correction (3)
to the filtered position the forecast starts from, which velocities alone cannot make.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["TrajectoryRNN"]


class TrajectoryRNN(nn.Module):
    """Encoder-decoder RNN.

    Parameters
    ----------
    input_size : int
        Features per history step (3 for the published velocity or position models).
    hidden_size : int
        Width H of both RNNs (the paper: 64, 128, 256).
    num_layers : int
        Depth L of both RNNs (the paper: 2, 3, 5).
    horizon : int
        Decoder steps (10 = 1 s at 0.1 s).
    dropout : float
        Dropout between stacked layers (the paper: 0.5).
    cell : {"gru", "lstm"}
        Recurrent cell.
    bidirectional : bool
        Bidirectional encoder.
    uncertainty : bool
        Add the log-variance head.
    offset : bool
        Add the start-offset head.
    """

    def __init__(
        self,
        input_size: int = 3,
        hidden_size: int = 64,
        num_layers: int = 2,
        horizon: int = 10,
        dropout: float = 0.5,
        cell: str = "gru",
        bidirectional: bool = False,
        uncertainty: bool = False,
        offset: bool = False,
    ) -> None:
        super().__init__()
        if cell not in ("gru", "lstm"):
            raise ValueError(f"cell must be 'gru' or 'lstm'; got {cell!r}")
        rnn = nn.GRU if cell == "gru" else nn.LSTM
        drop = dropout if num_layers > 1 else 0.0
        self.cell = cell
        self.horizon = horizon
        self.hidden_size = hidden_size
        self.num_layers = num_layers
        self.bidirectional = bidirectional
        self.gru1 = rnn(
            input_size, hidden_size, num_layers, batch_first=True, dropout=drop, bidirectional=bidirectional
        )
        self.gru2 = rnn(hidden_size, hidden_size, num_layers, batch_first=True, dropout=drop)
        self.fc = nn.Linear(hidden_size, 3)
        self.var_head = nn.Linear(hidden_size, 2) if uncertainty else None
        self.offset_head = nn.Linear(hidden_size, 3) if offset else None

    def _merge(self, h: torch.Tensor) -> torch.Tensor:
        if not self.bidirectional:
            return h
        L = self.num_layers
        return h.view(L, 2, h.shape[1], h.shape[2]).sum(dim=1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Map histories (B, N, input_size) to outputs (B, horizon, 3) and log-variances (B, horizon, 2) or None.

        Parameters
        ----------
        x : torch.Tensor (B, N, input_size)
            Normalised features of N history steps.
        """
        y, logvar, _ = self.forward_all(x)
        return y, logvar

    def forward_all(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        """As :meth:`forward`, and the start offset (B, 3) or None (no offset head).

        Parameters
        ----------
        x : torch.Tensor (B, N, input_size)
            Normalised features of N history steps.
        """
        _, state = self.gru1(x)
        if self.cell == "lstm":
            h, c = state
            state = (self._merge(h), self._merge(c))
            top = state[0][-1]
        else:
            state = self._merge(state)
            top = state[-1]
        zeros = x.new_zeros(x.shape[0], self.horizon, self.hidden_size)
        out, _ = self.gru2(zeros, state)
        y = self.fc(out)
        logvar = self.var_head(out) if self.var_head is not None else None
        offset = self.offset_head(top) if self.offset_head is not None else None
        return y, logvar, offset
