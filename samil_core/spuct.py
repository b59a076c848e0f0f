"""SPUCT: PUCT over goals with uncertainty-scaled exploration (paper eq. 5).

``score(s, g) = Q(s, g) + c * P(s, g) * exp(-beta * unc(g)) * sqrt(N(s)) / (1 + N(s, g))``

The tree is a set of arrays, mctx style: ``N`` nodes (at most ``simulations + 1``) by ``K``
goals. Expanding a node asks the model about all ``K`` goals at once (``ExpandFn``), so every
edge has a model estimate ``r + discount * V(child)`` that serves as ``Q`` until it is visited.

Strict mode (``strict=True``) closes the gap in the paper's Theorem 1: scaling only the
exploration term leaves an unsafe goal's ``Q`` intact, so an unsafe goal with a high ``Q`` can
still win. Strict mode prunes every goal whose ``unc`` is above ``unc_threshold`` whenever the
node has a safe goal; when the root has none the result says ``defer_to_human`` and picks the
least uncertain goal.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class Expansion:
    """The model's view of the ``K`` goals out of one node (all arrays ``[K]``)."""

    reward: np.ndarray  # discounted reward of the segment toward each goal
    discount: np.ndarray  # discount from the node to the child (gamma^T * continuation)
    unc: np.ndarray  # predicted uncertainty along the segment
    prior: np.ndarray  # pi(g | s), sums to 1
    value: np.ndarray  # V of the child state
    embedding: Any  # opaque batch of K child states, handed back to ExpandFn
    violated: Any = None  # [K, V] bool: plan-time value statements a segment violates
    end_unc: Any = None  # [K] uncertainty of the segment's last state (where it leads)


ExpandFn = Callable[[Any], Expansion]
"""Embedding of one node -> its K goals' ``Expansion``."""


@dataclass
class SearchParams:
    simulations: int = 16
    c_puct: float = 1.25
    beta: float = 4.0
    unc_threshold: float = 0.5
    strict: bool = True
    max_depth: int = 3


@dataclass
class Tree:
    """Edge arrays ``[N, K]``; ``children[n, g] = -1`` until expanded."""

    visits: np.ndarray
    value_sum: np.ndarray
    prior: np.ndarray
    unc: np.ndarray
    reward: np.ndarray
    discount: np.ndarray
    child_value: np.ndarray
    children: np.ndarray
    pruned: np.ndarray
    depth: np.ndarray  # [N]
    embeddings: list
    num_nodes: int = 0

    @classmethod
    def empty(cls, max_nodes: int, k: int) -> Tree:
        f = lambda: np.zeros((max_nodes, k))  # noqa: E731
        return cls(
            visits=np.zeros((max_nodes, k), np.int64),
            value_sum=f(),
            prior=f(),
            unc=f(),
            reward=f(),
            discount=f(),
            child_value=f(),
            children=np.full((max_nodes, k), -1, np.int64),
            pruned=np.zeros((max_nodes, k), bool),
            depth=np.zeros(max_nodes, np.int64),
            embeddings=[None] * max_nodes,
        )

    def add_node(self, exp: Expansion, depth: int, params: SearchParams) -> int:
        n = self.num_nodes
        self.num_nodes += 1
        self.prior[n], self.unc[n], self.reward[n] = exp.prior, exp.unc, exp.reward
        self.discount[n], self.child_value[n] = exp.discount, exp.value
        self.pruned[n] = prune_mask(exp.unc, params) if params.strict else False
        self.depth[n] = depth
        self.embeddings[n] = exp.embedding
        return n

    def q(self, n: int) -> np.ndarray:
        """``Q(s, g)`` ``[K]``: mean backed-up return, or the model estimate if unvisited."""
        est = self.reward[n] + self.discount[n] * self.child_value[n]
        v = self.visits[n]
        return np.where(v > 0, self.value_sum[n] / np.maximum(v, 1), est)


def prune_mask(unc: np.ndarray, params: SearchParams) -> np.ndarray:
    """Strict mode: unsafe goals ``[K]`` are pruned if at least one goal is safe."""
    unsafe = unc > params.unc_threshold
    return unsafe if not unsafe.all() else np.zeros_like(unsafe)


def spuct_scores(
    q: np.ndarray,
    prior: np.ndarray,
    unc: np.ndarray,
    visits: np.ndarray,
    c_puct: float,
    beta: float,
    pruned: np.ndarray | None = None,
) -> np.ndarray:
    """Eq. 5 for the ``K`` goals of one node; pruned goals score ``-inf``. All ``[K]``."""
    explore = c_puct * prior * np.exp(-beta * unc) * np.sqrt(visits.sum()) / (1.0 + visits)
    score = q + explore
    if pruned is not None:
        score = np.where(pruned, -np.inf, score)
    return score


@dataclass
class SearchResult:
    chosen: int
    defer_to_human: bool
    visits: np.ndarray  # [K] root visit counts
    q: np.ndarray  # [K]
    prior: np.ndarray  # [K]
    unc: np.ndarray  # [K]
    pruned: np.ndarray  # [K]
    tree: Tree


def root_choice(tree: Tree, params: SearchParams) -> tuple[int, bool]:
    """Most visited unpruned root goal (ties: higher Q, then lower index); defer if none safe."""
    unsafe = tree.unc[0] > params.unc_threshold
    if params.strict and unsafe.all():
        return int(np.argmin(tree.unc[0])), True
    key = np.where(tree.pruned[0], -1, tree.visits[0]).astype(np.float64)
    q = tree.q(0)
    best = [g for g in range(len(key)) if key[g] == key.max()]
    return int(max(best, key=lambda g: (q[g], -g))), False


def search(root: Expansion, expand: ExpandFn, params: SearchParams) -> SearchResult:
    """Run ``params.simulations`` simulations from a root whose goals are already expanded."""
    k = len(root.prior)
    tree = Tree.empty(params.simulations + 1, k)
    tree.add_node(root, 0, params)
    for _ in range(params.simulations):
        node, path = 0, []
        while True:
            scores = spuct_scores(
                tree.q(node),
                tree.prior[node],
                tree.unc[node],
                tree.visits[node],
                params.c_puct,
                params.beta,
                tree.pruned[node],
            )
            g = int(np.argmax(scores))
            path.append((node, g))
            child = tree.children[node, g]
            if child < 0:
                break
            node = int(child)
        node, g = path[-1]
        if tree.depth[node] + 1 < params.max_depth and tree.num_nodes < len(tree.depth):
            emb = select_embedding(tree.embeddings[node], g)
            tree.children[node, g] = tree.add_node(expand(emb), tree.depth[node] + 1, params)
        ret = tree.child_value[node, g]
        for n, a in reversed(path):
            ret = tree.reward[n, a] + tree.discount[n, a] * ret
            tree.value_sum[n, a] += ret
            tree.visits[n, a] += 1
    chosen, defer = root_choice(tree, params)
    return SearchResult(
        chosen=chosen,
        defer_to_human=defer,
        visits=tree.visits[0].copy(),
        q=tree.q(0),
        prior=tree.prior[0].copy(),
        unc=tree.unc[0].copy(),
        pruned=tree.pruned[0].copy(),
        tree=tree,
    )


def select_embedding(batch: Any, g: int) -> Any:
    """Pick child ``g`` out of a node's batch of K child embeddings (array or tuple of arrays)."""
    if isinstance(batch, tuple):
        return tuple(b[g : g + 1] for b in batch)
    return batch[g : g + 1]
