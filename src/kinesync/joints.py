"""Which joints of a skeleton are its feet and hands, found by name (any naming convention
of the common rigs: LeftFoot, lFoot, L_foot, foot.L, LeftToeBase, rHand, ...)."""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from .errors import InputError

if TYPE_CHECKING:
    from .io.bvh import BvhTake

__all__ = ["find_feet", "hand_nodes"]

_HAND = re.compile(r"hand$", re.IGNORECASE)

_TOE = re.compile(r"toe", re.IGNORECASE)
_FOOT = re.compile(r"foot|ankle", re.IGNORECASE)



def parent_indices(nodes: Sequence[Any]) -> list[int]:
    """The index of each node's parent in ``nodes`` (a skeleton's nodes in file order,
    parents before children), -1 for the root."""
    index = {id(nd): i for i, nd in enumerate(nodes)}
    return [-1 if nd.parent is None else index[id(nd.parent)] for nd in nodes]


def bones_of(take: Any) -> list[list[int]]:
    """[parent, child] indices (into ``take.node_names``) of every bone of a BVH take."""
    index = {nm: i for i, nm in enumerate(take.node_names)}
    bones = []
    for nd in take.bvh.nodes:
        par = getattr(nd, "parent", None)
        if par is not None and nd.name in index and par.name in index:
            bones.append([index[par.name], index[nd.name]])
    return bones


def _side(name: str) -> str | None:
    """ "L", "R" or None from a joint name (LeftFoot, lFoot, L_foot, foot.L, foot_l, ...)."""
    base = re.split(r"[:|]", name)[-1]
    if base.startswith("EndSite"):
        base = base[len("EndSite") :]
    low = base.lower()
    for side, word in (("L", "left"), ("R", "right")):
        c = word[0]
        if low.startswith(word) or low.endswith(word):
            return side
        if len(base) >= 2 and low[0] == c and (base[1].isupper() or base[1] in "_.- "):
            return side
        if len(low) >= 2 and low[-1] == c and low[-2] in "_.- ":
            return side
    if "left" in low:
        return "L"
    if "right" in low:
        return "R"
    return None


def find_feet(take: BvhTake, names: Sequence[str] | None = None) -> tuple[str, ...]:
    """The foot/toe nodes used for foot height and contacts: (left, right).

    With ``names``, those exact nodes (checked). Otherwise the most distal toe/foot node of
    each leg: an end site under a toe joint, a toe joint, an end site under a foot/ankle
    joint, then a foot/ankle joint.
    """
    available = ", ".join(take.node_names)
    if names is not None:
        names = list(names)
        if not names:
            raise InputError(
                "the list of feet is empty",
                file=take.path,
                where="feet",
                hint=f'name them, e.g. feet = ["...", "..."]; nodes: {available}',
            )
        for nm in names:
            if nm not in take.node_names:
                raise InputError(
                    f"no node named {nm!r} for the feet",
                    file=take.path,
                    where="feet",
                    hint=f"available nodes: {available}",
                )
        return tuple(names)
    nodes = take.bvh.nodes
    depth: list[int] = []
    for p in parent_indices(nodes):
        depth.append(0 if p < 0 else depth[p] + 1)

    def tier(i: int) -> int | None:
        nd = nodes[i]
        if nd.is_end_site():
            parent = nd.parent.name if nd.parent is not None else ""
            if _TOE.search(parent):
                return 0
            if _FOOT.search(parent):
                return 2
            return None
        if _TOE.search(nd.name):
            return 1
        if _FOOT.search(nd.name):
            return 3
        return None

    best: dict[str, tuple[int, int, int]] = {}  # side -> (tier, -depth, index)
    for i, nd in enumerate(nodes):
        t = tier(i)
        if t is None:
            continue
        side = _side(nd.parent.name if nd.is_end_site() and nd.parent is not None else nd.name)
        if side is None:
            continue
        key = (t, -depth[i], i)
        if side not in best or key < best[side]:
            best[side] = key
    if "L" not in best or "R" not in best:
        found = ", ".join(take.node_names[k[2]] for k in best.values()) or "none"
        raise InputError(
            "the BVH has no toe or foot joint for both feet (found: " + found + ")",
            file=take.path,
            hint='name them with feet = ["<left>", "<right>"] in the scene; nodes: ' + available,
        )
    return (take.node_names[best["L"][2]], take.node_names[best["R"][2]])


def hand_nodes(node_names: tuple[str, ...]) -> list[int]:
    """Indices of the hand joints (a name ending in "hand", e.g. LeftHand, rHand)."""
    return [i for i, n in enumerate(node_names)
            if _HAND.search(n) and not n.startswith("EndSite")]


#: The joint name every performer has: its root (the skeleton's root, or a 3D video's
#: centroid track), as the scene's ``root`` chooses.
ROOT = "root"


def joint_index(node_names: Sequence[str], name: str, who: str) -> int:
    """The index of joint ``name`` in ``node_names`` (exact, else the one case-insensitive
    match); an InputError naming the performer ``who`` and the nearest joint names when
    there is none. End sites are not joints."""
    import difflib

    joints = [n for n in node_names if not n.startswith("EndSite")]
    if name in joints:
        return list(node_names).index(name)
    folded = [n for n in joints if n.casefold() == name.casefold()]
    if len(folded) == 1:
        return list(node_names).index(folded[0])
    close = difflib.get_close_matches(name, joints, n=4, cutoff=0.4)
    raise InputError(f"{who} has no joint {name!r}" + (f"; nearest: {', '.join(close)}"
                                                      if close else ""),
                     where=f"performer {who!r}",
                     hint=f"{who}'s joints: {', '.join(joints[:40])}"
                     + (" ..." if len(joints) > 40 else "") + f"; \"{ROOT}\" is its root")
