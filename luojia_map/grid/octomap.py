"""OctoMap ``.bt`` (binary, max-likelihood) and ``.ot`` (full, log-odds) files.

Layout as liboctomap 1.9/1.10 reads and writes it (``AbstractOcTree``,
``OccupancyOcTreeBase::readBinaryNode/writeBinaryNode``, ``OcTreeDataNode::readData``):
a text header (``# Octomap OcTree binary file`` / ``# Octomap OcTree file``, ``id OcTree``,
``size N``, ``res R``, ``data``), then the nodes depth-first in pre-order.

- ``.bt``: per inner node two bytes (children 0-3, then 4-7), child ``i`` in bits
  ``2(i mod 4), 2(i mod 4)+1``: ``01`` free leaf, ``10`` occupied leaf, ``11`` inner, ``00``
  absent; the records of inner children follow in child order. The tree is pruned (eight
  equal leaf children become one leaf) as ``writeBinary`` does after ``toMaxLikelihood``.
- ``.ot``: per node a float32 log-odds and a child-existence byte, then its children.

Child index at depth ``d`` (root 0) uses key bit ``15 - d``: ``bx + 2 by + 4 bz``.

The tree is built bottom-up a level at a time with numpy (group by parent prefix, collapse
uniform octets); pre-order is a sort by (Morton code padded to full depth, depth), because a
node's padded code is its first descendant's and siblings sort by child index.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np

from luojia_map.errors import InputError
from luojia_map.grid.dense import FREE, OCCUPIED, UNKNOWN, DenseGrid
from luojia_map.grid.occupancy import KEY_OFFSET, TREE_DEPTH, OccupancyGrid, logit
from luojia_map.outputs import atomic_path

BT_HEADER = "# Octomap OcTree binary file"
OT_HEADER = "# Octomap OcTree file"
_COMMENT = "# (feel free to add / change comments, but leave the first line as it is!)\n#\n"
CODE_FREE, CODE_OCC, CODE_INNER = 1, 2, 3
#: Log-odds liboctomap gives max-likelihood leaves (default clamping thresholds).
LOGODDS_OCC = logit(0.971)
LOGODDS_FREE = logit(0.1192)


@dataclass
class _Level:
    """Nodes kept at one depth, in Morton order: code, leaf flag, value, parent's inner rank."""

    code: np.ndarray  # (n,) int64 Morton code of the key prefix at this depth
    leaf: np.ndarray  # (n,) bool
    value: np.ndarray  # (n,) leaf value (state code or log-odds); inner: max of children
    parent: np.ndarray  # (n,) index among the inner nodes of the level above


def _spread3(v: np.ndarray) -> np.ndarray:
    """Spread the low 16 bits of v to every third bit (Morton interleave helper)."""
    x = np.asarray(v, np.int64) & 0xFFFF
    for shift, mask in (
        (16, 0x0000_FF00_00FF),
        (8, 0xF00F_00F0_0F00F),
        (4, 0x30C3_0C30_C30C3),
        (2, 0x9249_2492_49249),
    ):
        x = (x | (x << shift)) & mask
    return x


def morton(keys: np.ndarray) -> np.ndarray:
    """48-bit Morton code of 16-bit keys (N, 3); its 3-bit digits are OctoMap child indices."""
    k = np.asarray(keys, np.int64)
    return _spread3(k[:, 0]) | (_spread3(k[:, 1]) << 1) | (_spread3(k[:, 2]) << 2)


def _build_tree(keys: np.ndarray, values: np.ndarray, prune: bool = True) -> list[_Level]:
    """Levels 0..16 of the octree over depth-16 ``keys`` with leaf ``values``.

    Sorted by Morton code, siblings are contiguous at every depth (the parent code is the
    child code >> 3), so each level is one grouping pass. With ``prune``, eight sibling
    leaves with equal values become one leaf of that value (never the root).
    """
    m = morton(keys)
    order = np.argsort(m, kind="stable")
    m, v = m[order], np.asarray(values)[order]
    if len(m) > 1 and (np.diff(m) == 0).any():
        raise ValueError("duplicate cell keys")
    leaf = np.ones(len(m), bool)
    levels: list[_Level] = [None] * (TREE_DEPTH + 1)  # type: ignore[list-item]  # all set below
    for depth in range(TREE_DEPTH, 0, -1):
        par = m >> 3
        start = np.flatnonzero(np.r_[True, par[1:] != par[:-1]])
        count = np.diff(np.r_[start, len(par)])
        vmax = np.maximum.reduceat(v, start)
        collapse = np.zeros(len(start), bool)
        if prune and depth > 1:
            vmin = np.minimum.reduceat(v, start)
            all_leaf = np.logical_and.reduceat(leaf, start)
            collapse = (count == 8) & all_leaf & (vmin == vmax)
        group = np.repeat(np.arange(len(start)), count)
        keep = ~collapse[group]
        inner_rank = (np.cumsum(~collapse) - 1).astype(np.int32)
        levels[depth] = _Level(m[keep], leaf[keep], v[keep], inner_rank[group[keep]])
        m, v, leaf = par[start], vmax, collapse
    levels[0] = _Level(m, np.zeros(len(m), bool), v, np.zeros(len(m), np.int64))
    return levels


def _preorder(levels: list[_Level], inner_only: bool) -> tuple[np.ndarray, np.ndarray]:
    """(depth, index within level) of the nodes in pre-order."""
    codes, depths, idx = [], [], []
    for d, lv in enumerate(levels):
        sel = np.flatnonzero(~lv.leaf) if inner_only else np.arange(len(lv.code))
        # a node's code at full depth, then its depth: one sort key (48 + 5 bits) orders
        # a parent before its children and siblings by code
        codes.append(((lv.code[sel] << (3 * (TREE_DEPTH - d))) << 5) | d)
        depths.append(np.full(len(sel), d, np.int8))
        idx.append(sel.astype(np.int32))
    key, depth, index = (np.concatenate(a) for a in (codes, depths, idx))
    order = np.argsort(key, kind="stable")
    return depth[order], index[order]


def _cells_of(source: OccupancyGrid | DenseGrid) -> tuple[np.ndarray, np.ndarray, float]:
    """Depth-16 keys, log-odds and resolution of the known cells of a grid."""
    if isinstance(source, OccupancyGrid):
        keys, lo = source.known()
        return keys, lo.astype(np.float32), source.resolution
    if isinstance(source, DenseGrid):
        idx = np.argwhere(source.states != UNKNOWN)
        st = source.states[idx[:, 0], idx[:, 1], idx[:, 2]]
        # Keys of the cell centres: exact for key-aligned grids, nearest cell otherwise.
        centres = source.center_of(idx)
        keys = np.floor(centres * (1.0 / source.resolution)).astype(np.int64) + KEY_OFFSET
        if len(keys) and (keys.min() < 0 or keys.max() >= 2 * KEY_OFFSET):
            raise InputError("grid extends beyond the OctoMap key range")
        lo = np.where(st == OCCUPIED, LOGODDS_OCC, LOGODDS_FREE).astype(np.float32)
        return keys, lo, float(source.resolution)
    raise TypeError(f"expected an OccupancyGrid or DenseGrid, got {type(source).__name__}")


def _header(first_line: str, size: int, res: float) -> bytes:
    # Resolution as std::ostream prints a double by default: 6 significant digits.
    return f"{first_line}\n{_COMMENT}id OcTree\nsize {size}\nres {res:g}\ndata\n".encode()


#: The .bt writer builds the tree one subtree of this depth at a time (12.8 m cubes at
#: 0.1 m): the arrays of a whole mine's 4 million cells at once peaked at 340 MB.
_SUBTREE_DEPTH = 9


@dataclass(frozen=True)
class _Subtree:
    """A node's part of a .bt: its 2-bit code as a child, its records, its node count."""

    code: int  # 0 absent, CODE_FREE / CODE_OCC leaf, CODE_INNER
    records: bytes
    nodes: int


def bt_bytes(source: OccupancyGrid | DenseGrid) -> bytes:
    """The ``.bt`` file content of a grid (occupied: log-odds >= 0, free otherwise).

    Built one depth-3 subtree at a time: a subtree's records are contiguous in pre-order,
    so the file is the nodes above them, each record followed by its children's, with the
    subtrees' records spliced in; eight equal leaf children are pruned to one leaf at every
    depth but the root's children, as the whole-tree build would.
    """
    subtrees: dict[int, _Subtree] = {}
    for sub, keys, lo in _cells_by_subtree(source):
        state = np.where(lo >= 0, CODE_OCC, CODE_FREE).astype(np.int8)
        del lo
        levels = _build_tree(keys, state)
        del keys, state
        node = levels[_SUBTREE_DEPTH]
        if node.leaf[0]:  # the whole subtree is one pruned leaf
            subtrees[sub] = _Subtree(int(node.value[0]), b"", 1)
            continue
        total, recs = _bt_records(levels)
        # its own records and nodes come after those of its ancestors (one per depth above)
        subtrees[sub] = _Subtree(
            CODE_INNER, recs[_SUBTREE_DEPTH:].tobytes(), total - _SUBTREE_DEPTH
        )
    if not subtrees:
        raise InputError("the map is empty: no known cells to write")
    root = _top_node(subtrees, sorted(subtrees), 0, 0)
    return _header(BT_HEADER, root.nodes, source.resolution) + root.records


def _top_node(
    subtrees: dict[int, _Subtree], present: list[int], prefix: int, depth: int
) -> _Subtree:
    """The node above the subtrees with Morton ``prefix`` at ``depth`` (``present``: the
    sorted subtree codes under it): its record and its children's, pruned where its
    children may be (below the root's)."""
    if depth == _SUBTREE_DEPTH:
        return subtrees[prefix]
    shift = 3 * (_SUBTREE_DEPTH - depth - 1)
    kids = []
    for i in range(8):
        child = 8 * prefix + i
        under = [c for c in present if c >> shift == child]
        kids.append(_top_node(subtrees, under, child, depth + 1) if under else _Subtree(0, b"", 0))
    codes = np.array([k.code for k in kids])
    if not codes.any():
        return _Subtree(0, b"", 0)
    if depth >= 1 and (codes == codes[0]).all() and codes[0] in (CODE_FREE, CODE_OCC):
        return _Subtree(int(codes[0]), b"", 1)  # eight equal leaves: one leaf
    body = _record(codes) + b"".join(k.records for k in kids if k.code == CODE_INNER)
    return _Subtree(CODE_INNER, body, 1 + sum(k.nodes for k in kids))


def _record(child_codes: np.ndarray) -> bytes:
    """One inner node's two bytes: child i's 2-bit code at bits 2(i mod 4) of byte i // 4."""
    c = np.asarray(child_codes, np.int64)
    b0 = c[0] | c[1] << 2 | c[2] << 4 | c[3] << 6
    b1 = c[4] | c[5] << 2 | c[6] << 4 | c[7] << 6
    return bytes([int(b0), int(b1)])


def _cells_by_subtree(
    source: OccupancyGrid | DenseGrid,
) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """(Morton index of the depth-3 subtree, depth-16 keys, log-odds) of a grid's cells."""
    if isinstance(source, OccupancyGrid):
        yield from source.known_by_subtree(_SUBTREE_DEPTH)
        return
    keys, lo, _ = _cells_of(source)
    sub = morton(keys >> (TREE_DEPTH - _SUBTREE_DEPTH))
    for c in np.unique(sub):
        sel = sub == c
        yield int(c), keys[sel], lo[sel]


def _bt_records(levels: list[_Level]) -> tuple[int, np.ndarray]:
    """The node count and the (n, 2) uint8 records of the inner nodes, in pre-order."""
    n_inner = [int((~lv.leaf).sum()) for lv in levels]
    size = sum(len(lv.code) for lv in levels)
    # Two bytes per inner node, filled from its children's codes.
    offsets = np.cumsum([0, *n_inner])
    body = np.zeros(2 * offsets[-1], np.int64)
    for d in range(1, TREE_DEPTH + 1):
        lv = levels[d]
        code = np.where(lv.leaf, lv.value, CODE_INNER).astype(np.int64)
        slot = lv.code & 7
        pos = 2 * (offsets[d - 1] + lv.parent) + (slot >> 2)
        # each (byte, bit pair) gets one child, so a weighted bincount is an exact OR
        body += np.bincount(pos, weights=code << (2 * (slot & 3)), minlength=len(body)).astype(
            np.int64
        )
    # Pre-order of the inner nodes; record r of depth d is body[2*(offsets[d]+i) : +2].
    depth, index = _preorder(levels, inner_only=True)
    # Map (depth, index within level) to the rank among that level's inner nodes.
    rank = np.empty(len(depth), np.int64)
    for d in range(TREE_DEPTH + 1):
        sel = depth == d
        rank[sel] = np.searchsorted(np.flatnonzero(~levels[d].leaf), index[sel])
    rec = offsets[depth] + rank
    return size, np.stack([body[2 * rec], body[2 * rec + 1]], axis=1).astype(np.uint8)


def ot_bytes(source: OccupancyGrid | DenseGrid) -> bytes:
    """The ``.ot`` file content: every node's float32 log-odds and child mask, pre-order.

    Inner nodes carry the max of their children, as ``updateInnerOccupancy`` leaves them.
    A DenseGrid has no probabilities, so its cells get the clamping log-odds.
    """
    keys, lo, res = _cells_of(source)
    if len(keys) == 0:
        raise InputError("the map is empty: no known cells to write")
    levels = _build_tree(keys, lo)
    masks = []
    for d in range(TREE_DEPTH + 1):
        m = np.zeros(len(levels[d].code), np.int64)
        if d < TREE_DEPTH:
            ch = levels[d + 1]
            inner = np.flatnonzero(~levels[d].leaf)
            m += np.bincount(inner[ch.parent], weights=1 << (ch.code & 7), minlength=len(m)).astype(
                np.int64
            )
        masks.append(m)
    depth, index = _preorder(levels, inner_only=False)
    rec = np.zeros(len(depth), dtype=[("v", "<f4"), ("m", "u1")])
    for d in range(TREE_DEPTH + 1):
        sel = depth == d
        rec["v"][sel] = levels[d].value[index[sel]]
        rec["m"][sel] = masks[d][index[sel]]
    return _header(OT_HEADER, len(rec), res) + rec.tobytes()


def write_bt(grid_or_dense: OccupancyGrid | DenseGrid, path: str | os.PathLike[str]) -> Path:
    """Write an OctoMap binary tree (atomic); returns the path."""
    data = bt_bytes(grid_or_dense)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_ot(grid_or_dense: OccupancyGrid | DenseGrid, path: str | os.PathLike[str]) -> Path:
    """Write an OctoMap full tree with log-odds (atomic); returns the path."""
    data = ot_bytes(grid_or_dense)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def _parse_header(data: bytes, first: str, path: object) -> tuple[int, float, int]:
    """(size, resolution, offset of the body) of an OctoMap file."""
    if not data.startswith(first.encode()):
        raise InputError(f"{path}: not an OctoMap file (first line must be {first!r})")
    pos, size, res = 0, None, None
    while True:
        end = data.find(b"\n", pos)
        if end < 0:
            raise InputError(f"{path}: truncated OctoMap header")
        line = data[pos:end].decode("ascii", "replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        word, _, rest = line.partition(" ")
        try:
            if word == "id" and rest.strip() != "OcTree":
                raise InputError(f"{path}: unsupported tree type {rest.strip()!r} (need OcTree)")
            if word == "size":
                size = int(rest)
            elif word == "res":
                res = float(rest)
            elif word == "data":
                break
        except ValueError:
            raise InputError(f"{path}: bad header line {line!r}") from None
    if size is None or res is None or not res > 0:
        raise InputError(f"{path}: header lacks size or res")
    return size, res, pos


def _read(path: str | os.PathLike[str]) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror or exc}") from None


def _parse_preorder(
    follows: np.ndarray, path: object
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """Tree structure of a pre-order record stream, without a Python loop over nodes.

    ``follows[j, i]`` says child ``i`` of record ``j`` has its own record later in the stream.
    With ``c_j`` such children and ``P_j = Σ_{k<j}(c_k − 1)`` the pending-stack depth, the
    parent of record ``j`` is the last record ``i < j`` with ``P_i <= P_j`` (it pushed the
    stack slot ``j`` pops), and ``j`` is its ``(P_i + c_i − 1 − P_j)``-th such child.
    Returns the number of records, and per record its depth, key prefix (n, 3) and slot.
    """
    c = follows.sum(axis=1)
    P = np.concatenate([[0], np.cumsum(c - 1)])
    done = np.flatnonzero(P == -1)
    if len(done) == 0:
        raise InputError(f"{path}: truncated tree data")
    n = int(done[0])
    follows, c, P = follows[:n], c[:n], P[:n]
    parent = np.full(n, -1, np.int64)
    for v in range(int(P.max()) + 1):  # at most 7 × 16 + 1 distinct stack depths
        cand = np.flatnonzero(P <= v)
        js = np.flatnonzero(P == v)
        js = js[js > 0]
        parent[js] = cand[np.searchsorted(cand, js) - 1]
    kth = P[parent[1:]] + c[parent[1:]] - 1 - P[1:]
    order = np.argsort(~follows, axis=1, kind="stable")  # slots with records first, in order
    slot = np.zeros(n, np.int64)
    slot[1:] = order[parent[1:], kth]
    depth = np.zeros(n, np.int64)
    prefix = np.zeros((n, 3), np.int64)
    bits = np.stack([slot & 1, (slot >> 1) & 1, (slot >> 2) & 1], axis=1)
    known = np.zeros(n, bool)
    known[0] = True
    todo = np.arange(1, n)
    for _ in range(TREE_DEPTH):  # one pass per depth: a node is ready once its parent is
        if not len(todo):
            break
        ready = known[parent[todo]]
        j = todo[ready]
        depth[j] = depth[parent[j]] + 1
        prefix[j] = 2 * prefix[parent[j]] + bits[j]
        known[j] = True
        todo = todo[~ready]
    if len(todo) or depth.max(initial=0) > TREE_DEPTH:
        raise InputError(f"{path}: tree deeper than {TREE_DEPTH} levels")
    return n, depth, prefix, slot


def _tree_records(
    path: str | os.PathLike[str], header: str, record_bytes: int
) -> tuple[int, float, np.ndarray]:
    """The header's node count and resolution, and the body's whole records as bytes."""
    data = _read(path)
    size, res, off = _parse_header(data, header, path)
    body = np.frombuffer(data, np.uint8, offset=off)
    if len(body) < record_bytes:
        raise InputError(f"{path}: no tree data")
    return size, res, body[: len(body) // record_bytes * record_bytes]


def read_bt_leaves(
    path: str | os.PathLike[str],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Leaves of a ``.bt``: key prefixes (n, 3), depths (n,), occupied flags (n,), resolution."""
    size, res, body = _tree_records(path, BT_HEADER, 2)
    rec = body.reshape(-1, 2).astype(np.int64)
    slots = np.arange(8)
    codes = (rec[:, slots >> 2] >> (2 * (slots & 3))) & 3  # (n, 8)
    n, depth, prefix, _ = _parse_preorder(codes == CODE_INNER, path)
    codes = codes[:n]
    if depth.max(initial=0) >= TREE_DEPTH:
        raise InputError(f"{path}: tree deeper than {TREE_DEPTH} levels")
    leaf_rec, leaf_slot = np.nonzero((codes == CODE_FREE) | (codes == CODE_OCC))
    lb = np.stack([leaf_slot & 1, (leaf_slot >> 1) & 1, (leaf_slot >> 2) & 1], axis=1)
    leaf_prefix = 2 * prefix[leaf_rec] + lb
    leaf_depth = depth[leaf_rec] + 1
    occupied = codes[leaf_rec, leaf_slot] == CODE_OCC
    if n + len(leaf_rec) != size:
        raise InputError(f"{path}: header says {size} nodes, data holds {n + len(leaf_rec)}")
    return leaf_prefix, leaf_depth, occupied, res


def read_ot_leaves(
    path: str | os.PathLike[str],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Leaves of an ``.ot``: key prefixes (n, 3), depths (n,), log-odds (n,) float32, res."""
    size, res, body = _tree_records(path, OT_HEADER, 5)
    rec = np.frombuffer(body.tobytes(), dtype=[("v", "<f4"), ("m", "u1")])
    follows = ((rec["m"][:, None].astype(np.int64) >> np.arange(8)) & 1).astype(bool)
    n, depth, prefix, _ = _parse_preorder(follows, path)
    if n != size:
        raise InputError(f"{path}: header says {size} nodes, data holds {n}")
    leaf = cast(np.ndarray, ~follows[:n].any(axis=1))  # numpy's stubs: bool or array
    leaf[0] = n == 1 and leaf[0]
    return prefix[leaf], depth[leaf], rec["v"][:n][leaf].copy(), res


def read_bt(path: str | os.PathLike[str]) -> DenseGrid:
    """Read a ``.bt`` into a DenseGrid aligned with its keys (pruned leaves are expanded)."""
    prefix, depth, occupied, res = read_bt_leaves(path)
    return _leaves_to_dense(prefix, depth, occupied, res, path)


def read_ot(path: str | os.PathLike[str]) -> DenseGrid:
    """Read an ``.ot`` into a DenseGrid (occupied where log-odds >= 0, as liboctomap)."""
    prefix, depth, logodds, res = read_ot_leaves(path)
    return _leaves_to_dense(prefix, depth, logodds >= 0, res, path)


def read_ot_grid(path: str | os.PathLike[str]) -> OccupancyGrid:
    """Read an ``.ot`` into an OccupancyGrid with its log-odds (pruned leaves expanded)."""
    prefix, depth, logodds, res = read_ot_leaves(path)
    keys, idx = _expand(prefix, depth)
    return OccupancyGrid.from_cells(keys, logodds[idx], res)


def _expand(
    prefix: np.ndarray, depth: np.ndarray, limit: int = 50_000_000
) -> tuple[np.ndarray, np.ndarray]:
    """Depth-16 keys of leaves (pruned ones cover 8^(16-d) cells) and each key's leaf index."""
    span = 1 << (TREE_DEPTH - depth)
    if float(np.sum(span.astype(float) ** 3)) > limit:
        raise InputError(f"the tree expands to more than {limit} cells")
    keys, idx = [], []
    for s in np.unique(span):
        sel = np.flatnonzero(span == s)
        ax = np.arange(s)
        off = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
        keys.append((prefix[sel, None, :] * s + off[None]).reshape(-1, 3))
        idx.append(np.repeat(sel, len(off)))
    return np.concatenate(keys), np.concatenate(idx)


def _leaves_to_dense(
    prefix: np.ndarray, depth: np.ndarray, occupied: np.ndarray, res: float, path: object
) -> DenseGrid:
    if len(prefix) == 0:
        raise InputError(f"{path}: the tree has no known cells")
    span = 1 << (TREE_DEPTH - depth)
    lo_key = prefix * span[:, None]
    hi_key = lo_key + span[:, None]
    kmin, kmax = lo_key.min(axis=0), hi_key.max(axis=0)
    shape = tuple(int(v) for v in kmax - kmin)
    if np.prod(shape, dtype=float) > 2e9:
        raise InputError(f"{path}: the map is too large for a dense grid ({shape})")
    states = np.full(shape, UNKNOWN, np.int8)
    state = np.where(occupied, OCCUPIED, FREE).astype(np.int8)
    for s in np.unique(span):
        sel = np.flatnonzero(span == s)
        base = lo_key[sel] - kmin
        if s == 1:
            states[base[:, 0], base[:, 1], base[:, 2]] = state[sel]
            continue
        ax = np.arange(s)
        off = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
        per = max(1, (1 << 22) // len(off))
        for a in range(0, len(sel), per):  # chunks of leaves, each expanded with broadcasting
            b = base[a : a + per, None, :] + off[None]
            st = np.broadcast_to(state[sel[a : a + per], None], b.shape[:2])
            states[b[..., 0], b[..., 1], b[..., 2]] = st
    origin = (kmin - KEY_OFFSET).astype(float) * res
    return DenseGrid(origin=origin, resolution=res, states=states)
