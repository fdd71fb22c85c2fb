"""Inference of trained networks in float64 numpy: the MLP, its activations and input/output
normalisation. No torch: loading a model for prediction stays light and fast for one target."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _act(name: str, z: np.ndarray) -> np.ndarray:
    if name == "tanh":
        return np.tanh(z)
    if name == "relu":
        return np.maximum(z, 0.0)
    if name == "silu":
        return z / (1.0 + np.exp(-z))
    if name == "softplus":
        return np.logaddexp(0.0, z)
    from scipy.special import erf

    return 0.5 * z * (1.0 + erf(z / np.sqrt(2.0)))  # gelu (exact, as torch's default)


def _dact(name: str, z: np.ndarray) -> np.ndarray:
    if name == "tanh":
        return 1.0 - np.tanh(z) ** 2
    if name == "relu":
        return (z > 0).astype(z.dtype)
    if name in ("silu", "softplus"):
        s = 1.0 / (1.0 + np.exp(-z))
        return s * (1.0 + z * (1.0 - s)) if name == "silu" else s
    from scipy.special import erf

    return 0.5 * (1.0 + erf(z / np.sqrt(2.0))) + z * np.exp(-0.5 * z * z) / np.sqrt(2.0 * np.pi)


class NumpyMLP:
    """Inference of a trained MLP in float64 numpy: fast for one target (no torch dispatch).

    ``layers``: ``[(W (out, in), b (out,)), ...]``, ``activation`` between them (none after the
    last). ``net(x)``: ``(N, in)`` -> ``(N, out)``.
    """

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray]], activation: str) -> None:
        self.layers = [(np.asarray(W, dtype=float), np.asarray(b, dtype=float)) for W, b in layers]
        self.activation = activation

    def __call__(self, x: np.ndarray) -> np.ndarray:
        h = x
        for W, b in self.layers[:-1]:
            h = _act(self.activation, h @ W.T + b)
        W, b = self.layers[-1]
        return h @ W.T + b

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """``(N, out, in)`` d(output)/d(input) for inputs ``(N, in)``.

        Reverse mode, ``W_L D_{L-1} W_{L-1} ... D_1 W_1`` from the output side: the products are
        ``(N out, width)`` by ``(width, width')`` matrices (one BLAS call per layer), never an
        ``(N, width, in)`` array.
        """
        slopes = []
        h = x
        for W, b in self.layers[:-1]:
            z = h @ W.T + b
            slopes.append(_dact(self.activation, z))
            h = _act(self.activation, z)
        W = self.layers[-1][0]
        N, out = x.shape[0], W.shape[0]
        G = np.broadcast_to(W, (N,) + W.shape)
        for (Wi, _), slope in zip(reversed(self.layers[:-1]), reversed(slopes)):
            G = (G * slope[:, None, :]).reshape(N * out, -1) @ Wi
            G = G.reshape(N, out, -1)
        return np.array(G, dtype=float)


@dataclass
class Normaliser:
    """Per-column statistics: ``mean`` and ``std`` ``(k,)`` in the units of the values."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, values: np.ndarray) -> "Normaliser":
        """Statistics of ``values`` ``(N, k)``; a constant column keeps std 1."""
        std = values.std(axis=0)
        return cls(values.mean(axis=0), np.where(std > 1e-12, std, 1.0))

    def to_dict(self) -> dict:
        """``{"mean": [...], "std": [...]}`` for a checkpoint header."""
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, data: dict) -> "Normaliser":
        """The inverse of :meth:`to_dict`."""
        return cls(np.asarray(data["mean"], dtype=float), np.asarray(data["std"], dtype=float))
