"""Graph and temporal convolutions on the canonical skeleton (pure modules, channels last).

Node tensors are (B, T, J, C): batch, frames, joints (canonical order), channels. Edge tensors are
(B, T, E, C) with one edge per bone of ``wbr.skeleton.BONES`` (parent, child), E = J - 1.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import nn

Activation = Callable[[torch.Tensor], torch.Tensor]


def activation_fn(name: str) -> Activation:
    """The named activation: ``sigmoid`` (the published design), ``tanh``, ``leaky_relu`` or ``identity``."""
    table: dict[str, Activation] = {
        "sigmoid": torch.sigmoid,
        "tanh": torch.tanh,
        "leaky_relu": lambda x: nn.functional.leaky_relu(x, 0.2),
        "identity": lambda x: x,
    }
    if name not in table:
        raise ValueError(f"activation: expected one of {sorted(table)}, found {name!r}")
    return table[name]


def child_parent_matrices(parents: Sequence[int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Adjacency of a tree as two (J, J) 0/1 matrices.

    ``children[i, j] = 1`` when j is a child of i; ``parent[i, j] = 1`` when j is the parent of i.
    """
    n = len(parents)
    children = torch.zeros(n, n)
    parent = torch.zeros(n, n)
    for j, p in enumerate(parents):
        if p >= 0:
            children[p, j] = 1.0
            parent[j, p] = 1.0
    return children, parent


def edge_incidence(parents: Sequence[int]) -> tuple[torch.Tensor, torch.Tensor, list[int], list[int]]:
    """Edges of a tree (one per non-root joint, in child order) and their incidence on the nodes.

    Returns:
        child_edges: (J, E), 1 where edge e goes from node i to one of its children.
        parent_edge: (J, E), 1 where edge e goes from i's parent to i.
        edge_parent: (E,) parent node of each edge.
        edge_child: (E,) child node of each edge.
    """
    edges = [(p, c) for c, p in enumerate(parents) if p >= 0]
    n, e = len(parents), len(edges)
    child_edges = torch.zeros(n, e)
    parent_edge = torch.zeros(n, e)
    for k, (p, c) in enumerate(edges):
        child_edges[p, k] = 1.0
        parent_edge[c, k] = 1.0
    return child_edges, parent_edge, [p for p, _ in edges], [c for _, c in edges]


class DirectedGraphConv(nn.Module):
    """x_i <- act(W_r x_i + sum_{j in C(i)} W_c x_j + sum_{j in P(i)} W_p x_j + b).

    One weight matrix per role (self, children, parent), shared by all joints. Input and output
    (B, T, J, C_in) -> (B, T, J, C_out).
    """

    # Buffers (register_buffer), declared for the type checker: (J, J) adjacency matrices.
    a_child: torch.Tensor
    a_parent: torch.Tensor

    def __init__(self, c_in: int, c_out: int, parents: Sequence[int], activation: str = "sigmoid") -> None:
        super().__init__()
        self.w_self = nn.Linear(c_in, c_out)
        self.w_child = nn.Linear(c_in, c_out, bias=False)
        self.w_parent = nn.Linear(c_in, c_out, bias=False)
        children, parent = child_parent_matrices(parents)
        self.register_buffer("a_child", children, persistent=False)
        self.register_buffer("a_parent", parent, persistent=False)
        self.activation_name = activation
        self.act = activation_fn(activation)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, T, J, C_in) -> (B, T, J, C_out)."""
        from_children = torch.einsum("ij,btjc->btic", self.a_child, self.w_child(x))
        from_parent = torch.einsum("ij,btjc->btic", self.a_parent, self.w_parent(x))
        return self.act(self.w_self(x) + from_children + from_parent)


class EdgeNodeGraphConv(nn.Module):
    """Two-stage graph convolution with edge features (the bone lengths enter here).

    Stage 1, edges from their end nodes: e_ij <- act(W_e e_ij + W_- x_i + W_+ x_j), i the parent;
    stage 2, nodes from their edges: x_i <- act(W_r x_i + sum_{j in C(i)} W_c e_ij + W_p e_{P(i) i}).
    Nodes (B, T, J, C_in), edges (B, T, E, C_edge) -> nodes (B, T, J, C_out).
    """

    # Buffers (register_buffer), declared for the type checker: (J, E) incidence matrices and the
    # (E,) parent and child joint of each edge.
    m_child: torch.Tensor
    m_parent: torch.Tensor
    edge_parent: torch.Tensor
    edge_child: torch.Tensor

    def __init__(
        self, c_in: int, c_edge: int, c_out: int, parents: Sequence[int], activation: str = "sigmoid"
    ) -> None:
        super().__init__()
        self.w_edge = nn.Linear(c_edge, c_out)
        self.w_minus = nn.Linear(c_in, c_out, bias=False)
        self.w_plus = nn.Linear(c_in, c_out, bias=False)
        self.w_self = nn.Linear(c_in, c_out)
        self.w_child = nn.Linear(c_out, c_out, bias=False)
        self.w_parent = nn.Linear(c_out, c_out, bias=False)
        child_edges, parent_edge, edge_parent, edge_child = edge_incidence(parents)
        self.register_buffer("m_child", child_edges, persistent=False)
        self.register_buffer("m_parent", parent_edge, persistent=False)
        self.register_buffer("edge_parent", torch.tensor(edge_parent), persistent=False)
        self.register_buffer("edge_child", torch.tensor(edge_child), persistent=False)
        self.act = activation_fn(activation)

    def forward(self, x: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        """Nodes (B, T, J, C_in) and edges (B, T, E, C_edge) -> nodes (B, T, J, C_out)."""
        x_par = x.index_select(2, self.edge_parent)
        x_chi = x.index_select(2, self.edge_child)
        e_new = self.act(self.w_edge(e) + self.w_minus(x_par) + self.w_plus(x_chi))
        from_children = torch.einsum("ie,btec->btic", self.m_child, self.w_child(e_new))
        from_parent = torch.einsum("ie,btec->btic", self.m_parent, self.w_parent(e_new))
        return self.act(self.w_self(x) + from_children + from_parent)


class TemporalConv(nn.Module):
    """1-D convolution over frames, the same for every joint: (B, T, J, C_in) -> (B, T', J, C_out).

    Kernel 3, padding 1; stride 2 halves T (T must be even), stride 1 keeps it.
    """

    def __init__(self, c_in: int, c_out: int, stride: int) -> None:
        super().__init__()
        self.conv = nn.Conv1d(c_in, c_out, kernel_size=3, stride=stride, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, T, J, C_in) -> (B, T / stride, J, C_out)."""
        b, t, j, c = x.shape
        y = self.conv(x.permute(0, 2, 3, 1).reshape(b * j, c, t))
        return y.reshape(b, j, y.shape[1], y.shape[2]).permute(0, 3, 1, 2)


def upsample_time(x: torch.Tensor, factor: int = 2) -> torch.Tensor:
    """Nearest-neighbour upsampling over frames: (B, T, J, C) -> (B, factor * T, J, C)."""
    return x.repeat_interleave(factor, dim=1)
