"""Policy weights on the wire and on disk: plain tensors + a version, never pickle.

The format is safetensors (a header of names, dtypes and shapes, then raw bytes) with our
metadata: ``format``, ``version``, ``input_norm``, ``feature_dim``, ``n_actions``,
``gru_size``. Loading checks every name, shape and dtype against the receiving network and
refuses a mismatch with a message that names it.
"""

from __future__ import annotations

import json

import torch
from safetensors import SafetensorError
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from dgmem.common.errors import InvalidInput

FORMAT = "dgmem-policy-1"


class WeightsError(InvalidInput):
    """Weights that are malformed, of another format, or do not fit the network."""


HALF_MAX = 65504.0          # the largest finite float16


def encode_weights(net: torch.nn.Module, version: int, half: bool = False, **meta: int) -> bytes:
    """``net``'s tensors and ``meta``; ``half`` sends each float32 tensor as float16 (half the
    bytes; relative rounding error <= 2**-11) unless a value lies beyond float16's range,
    in which case that tensor stays float32. The receiver casts back to its own dtype."""
    state = {k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}
    if half:
        state = {k: v.half() if v.dtype == torch.float32 and
                 (v.numel() == 0 or float(v.abs().max()) <= HALF_MAX) else v
                 for k, v in state.items()}
    md = {"format": FORMAT, "version": str(int(version)),
          "input_norm": str(int(bool(getattr(net, "input_norm", False))))}
    md.update({k: str(v) for k, v in meta.items()})
    return st_save(state, metadata=md)


def read_metadata(data: bytes) -> dict[str, str]:
    """The safetensors header's metadata, without loading tensors."""
    if len(data) < 8:
        raise WeightsError("weights blob is shorter than a safetensors header")
    n = int.from_bytes(data[:8], "little")
    if n <= 0 or 8 + n > len(data):
        raise WeightsError("weights blob has an invalid safetensors header length")
    try:
        header = json.loads(data[8:8 + n])
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise WeightsError("weights blob header is not JSON") from None
    md = header.get("__metadata__") or {}
    if not isinstance(md, dict):
        raise WeightsError("weights metadata is not a map")
    return md


def decode_weights(data: bytes, net: torch.nn.Module) -> tuple[dict[str, torch.Tensor], int]:
    """Tensors and version from ``data``, checked against ``net``'s parameters."""
    md = read_metadata(data)
    if md.get("format") != FORMAT:
        raise WeightsError(f"weights format {md.get('format')!r}, expected {FORMAT!r}")
    try:
        version = int(md["version"])
    except (KeyError, ValueError):
        raise WeightsError("weights carry no integer version") from None
    # the input standardisation has no tensors, so only the metadata tells it: weights of a
    # network with it are wrong for one without it (and back). Older weights had none.
    theirs = md.get("input_norm", "0") == "1"
    ours = bool(getattr(net, "input_norm", False))
    if theirs != ours:
        raise WeightsError(f"weights of a policy with learner.input_norm = {str(theirs).lower()}"
                           f", this network has input_norm = {str(ours).lower()}")
    try:
        state = st_load(bytes(data))
    except (SafetensorError, Exception) as exc:  # safetensors raises several kinds
        raise WeightsError(f"weights do not parse: {exc}") from None
    expected = net.state_dict()
    missing = sorted(set(expected) - set(state))
    extra = sorted(set(state) - set(expected))
    if missing or extra:
        raise WeightsError(f"weights names differ: missing {missing[:3]}, unexpected {extra[:3]}")
    for k, ref in expected.items():
        got = state[k]
        if tuple(got.shape) != tuple(ref.shape):
            raise WeightsError(f"weights {k} has shape {tuple(got.shape)}, "
                               f"the network expects {tuple(ref.shape)}")
        if got.dtype != ref.dtype and not (got.dtype == torch.float16 and
                                           ref.dtype == torch.float32):
            raise WeightsError(f"weights {k} has dtype {got.dtype}, expected {ref.dtype}")
        # a NaN or inf anywhere makes the sum NaN or inf; only a finite sum that overflowed
        # needs the element-wise check (the sum is ~15x cheaper than isfinite on a 5 MB blob)
        if got.is_floating_point() and \
                not torch.isfinite(got.sum(dtype=torch.float64 if got.dtype == torch.float64
                                           else torch.float32)) \
                and not torch.isfinite(got).all():
            raise WeightsError(f"weights {k} holds NaN or inf")
    return state, version


def apply_weights(data: bytes, net: torch.nn.Module) -> int:
    """Load checked weights into ``net`` (float16 cast to its float32); return their version."""
    state, version = decode_weights(data, net)
    net.load_state_dict(state)          # copies into the existing tensors, casting the dtype
    return version
