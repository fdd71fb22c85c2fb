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


def _dact_from(name: str, z: np.ndarray, h: np.ndarray) -> np.ndarray:
    """The activation's derivative at ``z``, reusing its value ``h`` where that is cheaper."""
    if name == "tanh":
        return 1.0 - h * h
    return _dact(name, z)


#: Rows per block of a batch: a block's hidden activations (32 x 1500 x 8 bytes) stay in the
#: core's cache (measured: 3-4x faster than blocks of 256 rows or more for a 1500-unit layer).
BLOCK_ROWS = 32


class NumpyMLP:
    """Inference of a trained MLP in float64 numpy: fast for one target (no torch dispatch).

    ``layers``: ``[(W (out, in), b (out,)), ...]``, ``activation`` between them (none after the
    last). ``net(x)``: ``(N, in)`` -> ``(N, out)``; :meth:`value_and_jacobian` gives the outputs
    and ``(N, out, in)`` Jacobians in one pass. Batches are worked through in blocks of
    :data:`BLOCK_ROWS` rows, each row's arithmetic the same as alone.

    Examples
    --------
    >>> net = NumpyMLP([(np.eye(2), np.zeros(2)), (np.array([[1.0, 1.0]]), np.zeros(1))], "tanh")   # 2 -> 2 -> 1
    >>> np.round(net(np.array([[0.0, 0.5]])), 4)                          # (N, out)
    array([[0.4621]])
    >>> y, J = net.value_and_jacobian(np.zeros((5, 2)))
    >>> y.shape, J.shape, J[0]                                            # J: (N, out, in)
    ((5, 1), (5, 1, 2), array([[1., 1.]]))
    """

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray]], activation: str) -> None:
        self.layers = [(np.asarray(W, dtype=float), np.asarray(b, dtype=float)) for W, b in layers]
        self.activation = activation
        self._WT = [np.ascontiguousarray(W.T) for W, _ in self.layers]
        # One hidden layer: J[n] = W2 diag(act'(z_n)) W1 = act'(z_n) @ K, K[h, (o, i)] = W2[o, h] W1[h, i].
        self._K = None
        if len(self.layers) == 2:
            (W1, _), (W2, _) = self.layers
            self._K = np.ascontiguousarray((W2.T[:, :, None] * W1[:, None, :]).reshape(W1.shape[0], -1))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.value_and_jacobian(x, jacobian=False)[0]

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """``(N, out, in)`` d(output)/d(input) for inputs ``(N, in)``.

        Reverse mode, ``W_L D_{L-1} W_{L-1} ... D_1 W_1`` from the output side: the products are
        ``(n out, width)`` by ``(width, width')`` matrices (one BLAS call per layer and block),
        never an ``(N, width, in)`` array; one hidden layer is one product (see :meth:`value_and_jacobian`).
        """
        return self.value_and_jacobian(x, value=False)[1]

    def value_and_jacobian(self, x: np.ndarray, *, value: bool = True, jacobian: bool = True) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The outputs ``(N, out)`` and the Jacobians ``(N, out, in)`` d(output)/d(input) for inputs
        ``(N, in)``, in one pass through the layers (either None when not asked for).

        Example: ``y, J = net.value_and_jacobian(np.zeros((2, 3)))``.
        """
        x = np.asarray(x, dtype=float)
        N, n_in = x.shape
        if N <= BLOCK_ROWS:
            return self._block(x, value, jacobian)
        n_out = self.layers[-1][0].shape[0]
        y = np.empty((N, n_out)) if value else None
        J = np.empty((N, n_out, n_in)) if jacobian else None
        for start in range(0, N, BLOCK_ROWS):
            rows = slice(start, min(N, start + BLOCK_ROWS))
            yb, Jb = self._block(x[rows], value, jacobian)
            if value:
                y[rows] = yb
            if jacobian:
                J[rows] = Jb
        return y, J

    def _block(self, x: np.ndarray, value: bool, jacobian: bool):
        """:meth:`value_and_jacobian` of one block of rows."""
        n, n_in = x.shape
        WT, (_, b_out) = self._WT, self.layers[-1]
        if len(self.layers) == 1:
            W = self.layers[0][0]
            return (x @ WT[0] + b_out if value else None), (np.broadcast_to(W, (n,) + W.shape).copy() if jacobian else None)
        if self._K is not None and self.activation == "tanh":
            # One tanh layer (the default forward network), in place: h = tanh(z), act' = 1 - h^2.
            h = x @ WT[0]
            h += self.layers[0][1]
            np.tanh(h, out=h)
            y = h @ WT[1] + b_out if value else None
            if not jacobian:
                return y, None
            g = h * h
            np.subtract(1.0, g, out=g)
            return y, (g @ self._K).reshape(n, -1, n_in)
        h = x
        slopes = []  # act'(z) of each hidden layer, (n, width)
        for k, (W, b) in enumerate(self.layers[:-1]):
            z = h @ WT[k]
            z += b
            h = _act(self.activation, z)
            if jacobian:
                slopes.append(_dact_from(self.activation, z, h))
        y = h @ WT[-1] + b_out if value else None
        if not jacobian:
            return y, None
        if self._K is not None:  # one hidden layer: the Jacobian is one matrix product
            return y, (slopes[0] @ self._K).reshape(n, -1, n_in)
        W = self.layers[-1][0]
        out = W.shape[0]
        G = np.broadcast_to(W, (n,) + W.shape)  # reverse mode, from the output side
        for (Wi, _), slope in zip(reversed(self.layers[:-1]), reversed(slopes)):
            G = ((G * slope[:, None, :]).reshape(n * out, -1) @ Wi).reshape(n, out, -1)
        return y, np.array(G, dtype=float)


@dataclass
class Normaliser:
    """Per-column statistics: ``mean`` and ``std`` ``(k,)`` in the units of the values.

    Examples
    --------
    >>> norm = Normaliser.fit(np.array([[0.0, 100.0], [2.0, 100.0]]))    # (N, k): a constant column keeps std 1
    >>> norm.to_dict()
    {'mean': [1.0, 100.0], 'std': [1.0, 1.0]}
    >>> Normaliser.from_dict(norm.to_dict()).mean
    array([  1., 100.])
    """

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
