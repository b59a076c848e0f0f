"""Schemathesis hooks (``SCHEMATHESIS_HOOKS=tests.schemathesis_hooks``): valid binary bodies.

A JSON schema cannot say "rows of 60 finite little-endian float32 with |x| <= 1e6" about a
``format: binary`` string, so Schemathesis would send arbitrary bytes as positive examples;
these strategies generate what the schema's descriptions state (one row, which both
``/v1/score`` and ``/v1/plan`` accept).
"""

from __future__ import annotations

import io

import numpy as np
import schemathesis
from hypothesis import strategies as st

_row = st.lists(
    st.floats(-1e6, 1e6, width=32, allow_nan=False, allow_infinity=False), min_size=60, max_size=60
)


def _npy(row: list[float]) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.asarray([row], np.float32), allow_pickle=False)
    return buf.getvalue()


schemathesis.openapi.media_type(
    "application/octet-stream", _row.map(lambda r: np.asarray(r, "<f4").tobytes())
)
schemathesis.openapi.media_type("application/x-npy", _row.map(_npy))
