"""The fast wire: orjson responses and binary observation bodies.

Binary bodies (``/v1/score``, ``/v1/plan``):

- ``application/octet-stream``: little-endian float32, row-major, 60 values (240 bytes) per
  observation, no header;
- ``application/x-npy``: a NumPy ``.npy`` file of shape ``[B, 60]`` (or ``[60]``), any float
  dtype (no pickles).

The same bounds as JSON apply (finite, ``|x| <= 1e6``); the other fields come from query
parameters.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np
import orjson
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from app.schemas import OBS_BOUND, OBS_DIM

OCTET = "application/octet-stream"
NPY = "application/x-npy"
BINARY_TYPES = (OCTET, NPY)
ROW_BYTES = OBS_DIM * 4
_OPTS = orjson.OPT_SERIALIZE_NUMPY


class FastJSON(JSONResponse):
    """A JSON response rendered by orjson (numpy arrays and scalars included)."""

    def render(self, content: Any) -> bytes:
        return orjson.dumps(content, option=_OPTS)


def json_bytes(content: Any) -> bytes:
    return orjson.dumps(content, option=_OPTS)


def media_type(content_type: str | None) -> str:
    return (content_type or "application/json").split(";")[0].strip().lower()


def _invalid(msg: str, typ: str = "value_error") -> RequestValidationError:
    return RequestValidationError([{"type": typ, "loc": ["body"], "msg": msg}])


def observations(raw: bytes, kind: str, max_rows: int) -> np.ndarray:
    """``[B, 60]`` float32 from a binary body, or a 422 saying what is wrong with it."""
    if kind == OCTET:
        if len(raw) == 0 or len(raw) % ROW_BYTES:
            raise _invalid(
                f"an application/octet-stream body is rows of {OBS_DIM} little-endian float32"
                f" ({ROW_BYTES} bytes each); got {len(raw)} bytes"
            )
        obs = np.frombuffer(raw, dtype="<f4").reshape(-1, OBS_DIM)
    else:
        try:
            arr = np.load(io.BytesIO(raw), allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            raise _invalid(f"not a readable .npy file: {e}") from None
        if arr.dtype.kind not in "fiu" or arr.ndim not in (1, 2) or arr.shape[-1] != OBS_DIM:
            raise _invalid(
                f"the .npy array must be numeric of shape [B, {OBS_DIM}] or [{OBS_DIM}],"
                f" got {arr.dtype} {list(arr.shape)}"
            )
        obs = np.asarray(arr, np.float32).reshape(-1, OBS_DIM)
    if len(obs) == 0:
        raise _invalid("no observations")
    if len(obs) > max_rows:
        raise RequestValidationError(
            [
                {
                    "type": "too_long",
                    "loc": ["body"],
                    "msg": f"{len(obs)} observations exceed the limit of {max_rows}"
                    " (SAMIL_MAX_BATCH); split the batch",
                }
            ]
        )
    bad = ~np.isfinite(obs) | (np.abs(obs) > OBS_BOUND)
    if bad.any():
        rows = np.unique(np.nonzero(bad)[0])[:10].tolist()
        raise _invalid(f"observations {rows} hold non-finite values or |x| > {OBS_BOUND:g}")
    return obs


def to_npy(obs: np.ndarray) -> bytes:
    """``obs`` as ``.npy`` bytes (what a client sends as ``application/x-npy``)."""
    buf = io.BytesIO()
    np.save(buf, np.asarray(obs, np.float32), allow_pickle=False)
    return buf.getvalue()
