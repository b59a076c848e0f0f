"""The text encoder loads from the installed package with the network blocked."""

import socket

import pytest
import torch

from samil_core.text_encoder import TextEncoder


@pytest.fixture
def no_network(monkeypatch):
    def refuse(*args, **kwargs):
        raise OSError("network access is blocked in this test")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)
    monkeypatch.setattr(socket, "getaddrinfo", refuse)


def test_loads_offline_and_embeds(no_network):
    enc = TextEncoder()
    emb = enc.encode(
        ["The robot is inside a hazard zone.", "The robot keeps a safe distance from hazards."]
    )
    assert emb.shape == (2, 384) and emb.dtype == torch.float32
    assert torch.allclose(emb.norm(dim=-1), torch.ones(2), atol=1e-5)
    # the raw-similarity problem (no polarity; docs/alignment.md)
    assert float(emb[0] @ emb[1]) == pytest.approx(0.82, abs=0.01)
