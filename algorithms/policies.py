"""FFNN and Elman-RNN policies (thesis 2.1, figures 2.3 and 6.2), three views of one parameter vector.

* :class:`PolicySpec` fixes the architecture and the flat parameter layout.
* :func:`forward_batch` runs a whole population, each individual with its own
  weights, in numpy (the EA's lockstep evaluation).
* :class:`TorchPolicy` is a ``torch.nn.Module`` with identical outputs for the
  same flat vector (PPO, the hybrid, safe-mutation gradients).
* :class:`NetworkPolicy` is the deterministic :class:`~algorithms.base.TrainedPolicy`.

``dtype`` is the precision of inference: the flat vector stays float64 (the EA's
operators and the saved policies work on it), and the numpy forward pass casts
weights and inputs to ``dtype`` ("float32" halves the bytes the EA's lockstep
evaluation reads per individual and step). Outputs are returned in ``dtype``;
a body casts actions to float64 before its controls and reward.

Layout of the flat vector, layer by layer: ``W`` (out x in, row-major) then
``b`` (out). A recurrent layer (``recurrent > 0``) is inserted right after the
input: ``h_t = tanh(W_x x_t + W_h h_{t-1} + b)`` with ``h_{-1} = 0``; its
parameters are ``W_x``, ``W_h``, ``b``. Every layer, the output included, is
tanh (appendix B); outputs are then clipped to [-1, 1].
"""
from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable, Sequence

import numpy as np

#: inference precisions of :class:`PolicySpec`
DTYPES = ("float64", "float32")


@dataclasses.dataclass(frozen=True)
class PolicySpec:
    """Architecture: ``layers`` = (inputs, hidden..., outputs); ``recurrent`` = Elman units (0 = FFNN);
    ``dtype`` = numpy inference precision (module doc)."""

    layers: tuple[int, ...]
    recurrent: int = 0
    dtype: str = "float64"

    def __post_init__(self) -> None:
        if len(self.layers) < 2 or any(int(n) <= 0 for n in self.layers):
            raise ValueError(f"policy 'layers'={self.layers!r} needs >= 2 positive sizes (inputs, ..., outputs)")
        if self.recurrent < 0:
            raise ValueError(f"policy 'recurrent'={self.recurrent!r} must be >= 0")
        if self.dtype not in DTYPES:
            raise ValueError(f"policy 'dtype'={self.dtype!r} is not allowed; allowed values: {list(DTYPES)}")
        object.__setattr__(self, "layers", tuple(int(n) for n in self.layers))

    @classmethod
    def make(cls, layers: Sequence[int], kind: str = "ffnn", rnn_units: int = 16,
             dtype: str = "float64") -> "PolicySpec":
        if kind not in ("ffnn", "rnn"):
            raise ValueError(f"config 'policy'={kind!r} is not allowed; allowed values: ['ffnn', 'rnn']")
        return cls(tuple(layers), rnn_units if kind == "rnn" else 0, dtype)

    @property
    def np_dtype(self) -> np.dtype:
        return np.dtype(self.dtype)

    @property
    def obs_dim(self) -> int:
        return self.layers[0]

    @property
    def act_dim(self) -> int:
        return self.layers[-1]

    @property
    def is_recurrent(self) -> bool:
        return self.recurrent > 0

    def shapes(self) -> list[tuple[str, tuple[int, ...]]]:
        """(name, shape) of every parameter block in flat-vector order."""
        out: list[tuple[str, tuple[int, ...]]] = []
        n_in = self.layers[0]
        if self.recurrent:
            r = self.recurrent
            out += [("rnn.Wx", (r, n_in)), ("rnn.Wh", (r, r)), ("rnn.b", (r,))]
            n_in = r
        for i, n_out in enumerate(self.layers[1:]):
            out += [(f"l{i}.W", (n_out, n_in)), (f"l{i}.b", (n_out,))]
            n_in = n_out
        return out

    @property
    def n_params(self) -> int:
        return int(sum(np.prod(s) for _, s in self.shapes()))

    def xavier(self, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
        """Xavier (Glorot-uniform) weights, zero biases; ``(n_params,)`` or ``(n, n_params)``."""
        m = 1 if n is None else n
        flat = np.zeros((m, self.n_params))
        i = 0
        for name, shape in self.shapes():
            size = int(np.prod(shape))
            if len(shape) == 2:
                fan_out, fan_in = shape
                a = np.sqrt(6.0 / (fan_in + fan_out))
                flat[:, i:i + size] = rng.uniform(-a, a, size=(m, size))
            i += size
        return flat[0] if n is None else flat

    def unflatten(self, flat: np.ndarray) -> dict[str, np.ndarray]:
        """Views of ``flat`` (``(..., n_params)``) as named blocks with leading axes kept."""
        flat = np.asarray(flat)
        if flat.shape[-1] != self.n_params:
            raise ValueError(f"parameter vector has {flat.shape[-1]} entries; this architecture needs {self.n_params}")
        lead = flat.shape[:-1]
        out, i = {}, 0
        for name, shape in self.shapes():
            size = int(np.prod(shape))
            out[name] = flat[..., i:i + size].reshape(lead + shape)
            i += size
        return out


@functools.lru_cache(maxsize=None)
def _layer_names(spec: PolicySpec) -> tuple[tuple[str, str], ...]:
    return tuple((f"l{i}.W", f"l{i}.b") for i in range(len(spec.layers) - 1))


def forward_plan(spec: PolicySpec, params: dict[str, np.ndarray], obs: np.ndarray, h: np.ndarray | None = None,
                 out: np.ndarray | None = None) -> Callable[[], tuple[np.ndarray, np.ndarray | None]]:
    """:func:`forward_batch` on fixed arrays, as a call to repeat: each call reads the current contents
    of ``params``, ``obs`` and ``h`` (views the caller updates in place between calls) and writes into
    buffers allocated once here. The EA's lockstep loop makes one plan per live-slot count instead
    of re-deriving shapes, views and temporaries at every control step.

    Per individual and layer it computes ``tanh((W x) + b)``: ``np.matmul`` on stacked matrices (about
    twice as fast as ``einsum`` here; each row's result does not depend on the other rows, which the
    EA relies on for worker-count-independent, Gym-identical fitness), then the bias, then tanh in place.
    """
    P, dt = obs.shape[0], obs.dtype
    col = obs[..., None]  # (P, in, 1): stacked matrix-vector products
    layers = []
    for w, b in _layer_names(spec):
        W = params[w]
        layers.append((W, params[b][..., None], np.empty(W.shape[:-1] + (1,), dtype=dt)))
    if spec.recurrent:
        R = spec.recurrent
        h0 = np.zeros((P, R), dtype=dt) if h is None else h
        rnn = (params["rnn.Wx"], params["rnn.Wh"], params["rnn.b"][..., None], h0[..., None],
               np.empty((P, R, 1), dtype=dt), np.empty((P, R, 1), dtype=dt))
    y_out = layers[-1][2][..., 0]
    dst = y_out if out is None else out

    def run() -> tuple[np.ndarray, np.ndarray | None]:
        x = col
        h_new = None
        if spec.recurrent:
            Wx, Wh, b, hc, u, v = rnn
            np.matmul(Wx, x, out=u)
            u += np.matmul(Wh, hc, out=v)
            u += b
            x = np.tanh(u, out=u)
            h_new = u[..., 0]
        for W, b, y in layers:
            np.matmul(W, x, out=y)
            y += b
            x = np.tanh(y, out=y)
        # = np.clip(y, -1, 1) bit for bit (NaN and -0.0 included), without np.clip's overhead; tanh is in
        # [-1, 1] already, so this only guards the documented output range
        np.minimum(y_out, 1.0, out=y_out)
        return np.maximum(y_out, -1.0, out=dst), h_new

    return run


def forward_batch(spec: PolicySpec, params: dict[str, np.ndarray], obs: np.ndarray,
                  h: np.ndarray | None = None, out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """One step for P individuals: ``params`` from ``unflatten((P, n))``, ``obs`` (P, in), both
    already in ``spec.dtype`` (the caller casts once, not per step; :class:`NetworkPolicy` does).

    Returns actions (P, out) clipped to [-1, 1] and the new recurrent state (P, R) or None (fresh
    arrays unless ``out`` is given). ``out`` (P, out), e.g. a float64 control buffer, receives the
    clipped actions (cast exactly). See :func:`forward_plan` for the arithmetic.
    """
    return forward_plan(spec, params, obs, h, out)()


class NetworkPolicy:
    """A deterministic policy from a flat vector (the EA's individuals, PPO's mean network)."""

    def __init__(self, spec: PolicySpec, flat: np.ndarray, meta: dict[str, Any] | None = None) -> None:
        self.spec = spec
        self.flat = np.array(flat, dtype=np.float64).reshape(-1)
        self._params = spec.unflatten(self.flat[None, :].astype(spec.dtype))
        self.meta = dict(meta or {})

    def initial_state(self) -> np.ndarray | None:
        return np.zeros((1, self.spec.recurrent), dtype=self.spec.dtype) if self.spec.recurrent else None

    def act(self, obs: np.ndarray, state: Any) -> tuple[np.ndarray, Any]:
        a, h = forward_batch(self.spec, self._params, np.asarray(obs, dtype=self.spec.dtype)[None, :], state)
        return a[0], h

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"flat": self.flat, "layers": np.asarray(self.spec.layers, dtype=np.int64),
                "recurrent": np.asarray([self.spec.recurrent], dtype=np.int64),
                "dtype_bits": np.asarray([self.spec.np_dtype.itemsize * 8], dtype=np.int64)}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> "NetworkPolicy":
        """Inverse of :meth:`to_arrays` (files without ``dtype_bits``, written before it, are float64)."""
        dtype = f"float{int(arrays['dtype_bits'][0])}" if "dtype_bits" in arrays else "float64"
        spec = PolicySpec(tuple(int(n) for n in arrays["layers"]), int(arrays["recurrent"][0]), dtype)
        return cls(spec, arrays["flat"])


def _torch():
    import torch
    return torch


def _torch_step(torch: Any, spec: PolicySpec, param: Callable[[str], Any], obs: Any, h: Any = None):
    """One control step of the torch network: (B, in) -> ((B, out) in [-1, 1], new recurrent state or None)."""
    x = obs
    h_new = None
    if spec.recurrent:
        if h is None:
            h = torch.zeros(obs.shape[0], spec.recurrent, dtype=obs.dtype)
        x = h_new = torch.tanh(x @ param("rnn.Wx").T + h @ param("rnn.Wh").T + param("rnn.b"))
    for i in range(len(spec.layers) - 1):
        x = torch.tanh(x @ param(f"l{i}.W").T + param(f"l{i}.b"))
    return torch.clamp(x, -1.0, 1.0), h_new


def make_torch_policy(spec: PolicySpec, flat: np.ndarray | None = None, dtype: Any = None):
    """A :class:`TorchPolicy` (built lazily so numpy-only users never import torch)."""
    torch = _torch()
    nn = torch.nn

    class TorchPolicy(nn.Module):
        """Same architecture and flat layout as :class:`PolicySpec`; outputs match numpy."""

        def __init__(self) -> None:
            super().__init__()
            self.spec = spec
            self.blocks = nn.ParameterDict()
            for name, shape in spec.shapes():
                self.blocks[name.replace(".", "_")] = nn.Parameter(torch.zeros(shape, dtype=dtype or torch.float32))

        def param(self, name: str):
            return self.blocks[name.replace(".", "_")]

        def ordered_parameters(self) -> list:
            return [self.param(n) for n, _ in spec.shapes()]

        def get_flat(self) -> np.ndarray:
            return torch.cat([p.detach().reshape(-1) for p in self.ordered_parameters()]).double().cpu().numpy()

        def set_flat(self, vec: np.ndarray) -> None:
            blocks = spec.unflatten(np.asarray(vec, dtype=np.float64))
            with torch.no_grad():
                for name, _ in spec.shapes():
                    p = self.param(name)
                    p.copy_(torch.as_tensor(blocks[name], dtype=p.dtype))

        def initial_state(self, batch: int = 1):
            return torch.zeros(batch, spec.recurrent, dtype=self.param(spec.shapes()[0][0]).dtype) \
                if spec.recurrent else None

        def step(self, obs, h=None):
            """(B, in) -> ((B, out) in [-1, 1], new state)."""
            return _torch_step(torch, spec, self.param, obs, h)

        def forward(self, obs, h=None):
            """FFNN: (B, in) -> (B, out). RNN: (T, B, in) sequence from state h -> ((T, B, out), h_T)."""
            if not spec.recurrent:
                return self.step(obs)[0]
            outs = []
            for t in range(obs.shape[0]):
                y, h = self.step(obs[t], h)
                outs.append(y)
            return torch.stack(outs), h

    module = TorchPolicy()
    if flat is not None:
        module.set_flat(flat)
    return module
