"""The communication graph of a formation: vertices, weighted directed edges, the Laplacian
and the checks the formation law of Chapter 4's first stage relies on (connectivity, a
spanning tree for consensus).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

#: eigenvalues of the last few L + B, by the matrix's digest (Graph.eigenvalues).
_EIGENVALUES: dict = {}


# -- the graph ------------------------------------------------------------------------

@dataclass
class Graph:
    """Who listens to whom, and who sees the reference.

    Attributes:
        num_vehicles: N >= 1.
        edges: ``[i, j]`` or ``[i, j, weight]``: vehicle i listens to vehicle j with
            ``a_ij = weight`` (default 1), ``0 <= i, j < N``, ``i != j``, weight > 0.
            Directed; an undirected link is two edges (or ``symmetric: true``).
        pinning: ``b_i >= 0`` per vehicle (a list of N numbers), or a mapping
            ``{i: b_i}`` (the others 0): vehicle i's gain on its error to the reference.
        symmetric: every edge also in the other direction (an undirected graph).
    """
    num_vehicles: int = 1
    edges: list[list[float]] = field(default_factory=list)
    pinning: list[float] = field(default_factory=lambda: [1.0])
    symmetric: bool = False

    # -- constructors ------------------------------------------------------------------
    @classmethod
    def leader_follower(cls, num_vehicles, edges, leader=0, gain=1.0, symmetric=False):
        """Only ``leader`` is pinned (``b_leader = gain``)."""
        b = [0.0] * int(num_vehicles)
        b[int(leader)] = float(gain)
        return cls(int(num_vehicles), list(edges), b, symmetric).check()

    @classmethod
    def consensus(cls, num_vehicles, edges, kappa=0.1, symmetric=True):
        """Leaderless consensus with a rendezvous point: every vehicle pinned with the
        small ``kappa`` (``L + kappa I`` nonsingular; see the module doc)."""
        return cls(int(num_vehicles), list(edges), [float(kappa)] * int(num_vehicles),
                   symmetric).check()

    # -- checks ------------------------------------------------------------------------
    def check(self):
        """Validate and build the matrices; raise ValueError naming the field, or the
        vehicles that no pinned vehicle reaches.  Returns self."""
        n = self.num_vehicles
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"Graph.num_vehicles must be an integer >= 1, got {n!r}")
        n = int(n)
        A = np.zeros((n, n))
        for k, e in enumerate(self.edges):
            try:
                items = list(e)
            except TypeError:
                raise ValueError(f"Graph.edges[{k}] must be [i, j] or [i, j, weight], "
                                 f"got {e!r}") from None
            if len(items) not in (2, 3):
                raise ValueError(f"Graph.edges[{k}] must be [i, j] or [i, j, weight], "
                                 f"got {e!r}")
            i, j = items[0], items[1]
            w = 1.0 if len(items) == 2 else items[2]
            for name, idx in (("i", i), ("j", j)):
                if (isinstance(idx, bool) or not float(idx).is_integer()
                        or not 0 <= int(idx) < n):
                    raise ValueError(f"Graph.edges[{k}] = {e!r}: vehicle {name} = {idx!r} is "
                                     f"not an index 0..{n - 1}")
            i, j = int(i), int(j)
            if i == j:
                raise ValueError(f"Graph.edges[{k}] = {e!r}: a vehicle does not listen to "
                                 "itself (self-loop)")
            try:
                w = float(w)
            except (TypeError, ValueError):
                raise ValueError(f"Graph.edges[{k}] = {e!r}: the weight must be a number") \
                    from None
            if not (np.isfinite(w) and w > 0):
                raise ValueError(f"Graph.edges[{k}] = {e!r}: the weight a_{i}{j} must be > 0 "
                                 f"and finite, got {w!r}")
            pairs = [(i, j), (j, i)] if self.symmetric else [(i, j)]
            for (p, q) in pairs:
                if A[p, q] != 0.0:
                    raise ValueError(f"Graph.edges[{k}] = {e!r}: the edge {p} listens to {q} "
                                     "is given twice" + (" (symmetric: true adds the "
                                                         "reverse edge)" if self.symmetric
                                                         else ""))
                A[p, q] = w
        b = self._pinning_vector(n)
        self._A, self._b = A, b
        self._n = n
        unreached = self.unreachable()
        if unreached:
            pinned = [i for i in range(n) if b[i] > 0]
            raise ValueError(
                f"Graph: vehicle(s) {unreached} cannot be reached from the pinned set "
                f"{pinned} along the information flow (j -> i for an edge 'i listens to "
                "j'): no directed spanning forest rooted at pinned vehicles, so L + B is "
                "singular and they do not converge to the formation; add an edge from a "
                "reached vehicle or pin them")
        return self

    def _pinning_vector(self, n):
        p = self.pinning
        if isinstance(p, dict):
            b = np.zeros(n)
            for k, v in p.items():
                if isinstance(k, bool) or not float(k).is_integer() or not 0 <= int(k) < n:
                    raise ValueError(f"Graph.pinning: vehicle {k!r} is not an index "
                                     f"0..{n - 1}")
                b[int(k)] = float(v)
        else:
            try:
                b = np.asarray(p, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise ValueError(f"Graph.pinning must be N = {n} numbers or a mapping "
                                 f"{{i: b_i}}, got {p!r}") from None
            if b.size != n:
                raise ValueError(f"Graph.pinning must have one gain per vehicle (N = {n}), "
                                 f"got {b.size}: {p!r}")
        if not np.all(np.isfinite(b)) or np.any(b < 0):
            raise ValueError(f"Graph.pinning gains b_i must be finite and >= 0, got "
                             f"{b.tolist()}")
        if not np.any(b > 0):
            raise ValueError("Graph.pinning: no vehicle is pinned (all b_i = 0): nobody sees "
                             "the reference, L + B = L is singular (pin a leader, or every "
                             "vehicle with a small kappa for a rendezvous: "
                             "Graph.consensus)")
        return b

    def unreachable(self):
        """Vehicles no pinned vehicle reaches along the information flow (sorted)."""
        A, b, n = self._A, self._b, self._n
        reached = set(int(i) for i in np.flatnonzero(b > 0))
        frontier = list(reached)
        while frontier:
            j = frontier.pop()
            for i in np.flatnonzero(A[:, j] > 0):      # i listens to j: j informs i
                if int(i) not in reached:
                    reached.add(int(i))
                    frontier.append(int(i))
        return [i for i in range(n) if i not in reached]

    # -- matrices ------------------------------------------------------------------------
    def _ready(self):
        if not hasattr(self, "_A"):
            self.check()

    @property
    def n(self):
        self._ready()
        return self._n

    @property
    def adjacency(self):
        """A with ``A[i, j] = a_ij`` (i listens to j)."""
        self._ready()
        return self._A.copy()

    @property
    def laplacian(self):
        """``L = diag(A 1) - A``."""
        self._ready()
        return np.diag(self._A.sum(axis=1)) - self._A

    @property
    def pinning_gains(self):
        """b (N,)."""
        self._ready()
        return self._b.copy()

    @property
    def pinning_matrix(self):
        """``B = diag(b)``."""
        return np.diag(self.pinning_gains)

    def matrix(self):
        """``L + B``."""
        return self.laplacian + self.pinning_matrix

    def eigenvalues(self):
        """Eigenvalues of ``L + B`` (complex array, N).  A symmetric ``L + B`` (an
        undirected graph) takes the symmetric solver, a triangular one (a tree numbered
        from its root) its diagonal; the last few are remembered by the matrix (a large
        team's law is checked more than once: 1000 vehicles take seconds)."""
        M = self.matrix()
        key = hashlib.sha256(M.tobytes() + str(M.shape).encode()).hexdigest()
        vals = _EIGENVALUES.get(key)
        if vals is None:
            if np.array_equal(M, M.T):
                vals = np.linalg.eigvalsh(M).astype(complex)
            elif not np.any(np.triu(M, 1)) or not np.any(np.tril(M, -1)):
                vals = np.diag(M).astype(complex)
            else:
                vals = np.linalg.eigvals(M).astype(complex)
            while len(_EIGENVALUES) >= 8:
                _EIGENVALUES.pop(next(iter(_EIGENVALUES)))
            _EIGENVALUES[key] = vals
        return vals.copy()

    def neighbours(self, i):
        """[(j, a_ij)] of the vehicles i listens to, by j."""
        self._ready()
        return [(int(j), float(self._A[i, j])) for j in np.flatnonzero(self._A[i] > 0)]

    def edge_list(self):
        """[(i, j, a_ij)] of every directed edge (symmetric ones expanded)."""
        self._ready()
        return [(int(i), int(j), float(self._A[i, j])) for i, j in zip(*np.nonzero(self._A))]

    def is_unit_tree(self):
        """True for a unit-weight leader-follower tree (module doc: the global case)."""
        self._ready()
        A, b = self._A, self._b
        roots = [i for i in range(self._n) if b[i] > 0]
        if len(roots) != 1 or b[roots[0]] != 1.0 or np.any(A[roots[0]] != 0):
            return False
        return all(np.count_nonzero(A[i]) == 1 and np.all(A[i][A[i] > 0] == 1.0)
                   for i in range(self._n) if i != roots[0])
