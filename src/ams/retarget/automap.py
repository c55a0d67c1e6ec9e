"""Find the 17 keypoints in a skeleton nobody wrote a map for: names, hierarchy, geometry.

Real BVH files name their joints in many conventions (CMU ``LeftUpLeg``, MotionBuilder
``LeftHip``, Mixamo ``mixamorig:LeftUpLeg``, Bandai ``UpperLeg_L``, Blender ``thigh.L``,
``l_hip``, ...). A name is split into words, its side marker and namespace removed, and the
rest compared with synonyms of each body part. The hierarchy decides what names cannot: a
knee's hip is its nearest hip-named ancestor (or its parent), an elbow's shoulder keypoint
is the upper-arm joint above it whatever it is called. Where names fail, the rest pose
alone gives the keypoints: the two lowest leaves are the feet, the two laterally furthest
the hands, the highest the head. Every mapping is checked against the rest pose (legs
point down, the left side is on the left) before it is used.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from ams.errors import ClipError
from ams.retarget.skeletons import MAPPED, SkeletonMap

_WORD = re.compile(r"[A-Z]?[a-z]+|[A-Z]+(?![a-z])|\d+")
_LEFT, _RIGHT = {"left", "l", "lft"}, {"right", "r", "rt", "rgt"}
# Words that name the rig, not the body part (Mixamo, Blender's Rigify, 3ds Max Biped, ...).
_NOISE = {"bip", "mixamorig", "def", "org", "jnt", "joint", "bone", "bn", "rig"}
# Helper joints that sit on a limb without being one of its keypoints.
_SKIP = {"twist", "roll", "end", "nub", "site", "dummy", "share", "helper", "pad", "ik"}
STEMS: dict[str, set[str]] = {
    "hip": {"hip", "upleg", "upperleg", "thigh", "femur", "legupper", "leg1"},
    "knee": {"knee", "leg", "shin", "calf", "lowerleg", "leglower", "tibia", "crus", "leg2"},
    "ankle": {"ankle", "foot"},
    "toe": {"toe", "toes", "toebase", "ball", "toe0", "toe1", "footend", "forefoot"},
    "elbow": {"elbow", "forearm", "lowerarm", "armlower", "arm2"},
    "wrist": {"wrist", "hand"},
    "head": {"head"},
    "neck": {"neck", "neck1"},
}


@dataclass(frozen=True)
class JointName:
    side: str | None  # "left", "right" or None
    stem: str  # the remaining words, lower case, joined
    helper: bool  # a twist/roll/end joint


def parse_name(name: str) -> JointName:
    """Side and body-part stem of one joint name, in any of the common conventions."""
    bare = re.split(r"[:|]", name)[-1]
    words = [w.lower() for w in _WORD.findall(bare)]
    words = [w for w in words if w not in _NOISE and not w.isdigit()] or words
    side = None
    # A side word at either end first ("LeftUpLeg", "thigh.L"), then anywhere ("Bip01 L Thigh").
    for i in dict.fromkeys([0, len(words) - 1, *range(len(words))]):
        if 0 <= i < len(words) and words[i] in _LEFT | _RIGHT:
            side = "left" if words[i] in _LEFT else "right"
            words = words[:i] + words[i + 1:]
            break
    helper = any(w in _SKIP for w in words)
    return JointName(side, "".join(words), helper)


@dataclass
class Skeleton:
    """A joint tree with its rest pose in metres, Z-up (what the mapping is judged on)."""

    names: list[str]
    parents: list[int]
    rest: np.ndarray  # (J, 3)
    children: list[list[int]] = field(init=False)

    def __post_init__(self) -> None:
        self.children = [[] for _ in self.names]
        for j, p in enumerate(self.parents):
            if p >= 0:
                self.children[p].append(j)

    def ancestors(self, j: int) -> list[int]:
        out = []
        while self.parents[j] >= 0:
            j = self.parents[j]
            out.append(j)
        return out

    def descendants(self, j: int) -> list[int]:
        """Breadth first: nearer joints come first."""
        out, frontier = [], list(self.children[j])
        while frontier:
            out += frontier
            frontier = [c for f in frontier for c in self.children[f]]
        return out

    def leaves(self) -> list[int]:
        return [j for j, c in enumerate(self.children) if not c]


def _named(sk: Skeleton, parsed: list[JointName], part: str, side: str | None,
           among: list[int] | None = None) -> list[int]:
    pool = range(len(sk.names)) if among is None else among
    return [j for j in pool if parsed[j].stem in STEMS[part] and parsed[j].side == side
            and not parsed[j].helper]


def _first_real(sk: Skeleton, parsed: list[JointName], joints: list[int]) -> int | None:
    """The first joint of ``joints`` that is not a helper and sits away from its parent."""
    for j in joints:
        offset = np.linalg.norm(sk.rest[j] - sk.rest[sk.parents[j]]) if sk.parents[j] >= 0 \
            else 1.0
        if not parsed[j].helper and offset > 1e-6:
            return j
    return None


def _pick(sk: Skeleton, parsed: list[JointName], part: str, side: str | None,
          among: list[int]) -> int | None:
    """The first of ``among`` named like ``part``, else the first real joint of them."""
    named = _named(sk, parsed, part, side, among)
    return named[0] if named else _first_real(sk, parsed, among)


def map_by_names(sk: Skeleton) -> dict[str, str]:
    """Keypoint → joint name for every keypoint the names and hierarchy give."""
    parsed = [parse_name(n) for n in sk.names]
    found: dict[str, int] = {}
    for side in ("left", "right"):
        knees = _named(sk, parsed, "knee", side)
        if knees:
            knee = min(knees, key=lambda j: len(sk.ancestors(j)))  # the shallowest
            found[f"{side}_knee"] = knee
            hip = _pick(sk, parsed, "hip", side, sk.ancestors(knee))
            ankle = _pick(sk, parsed, "ankle", side, sk.descendants(knee))
            toe = _pick(sk, parsed, "toe", side, sk.descendants(ankle)) \
                if ankle is not None else None
            found.update({f"{side}_{k}": j for k, j in
                          (("hip", hip), ("ankle", ankle), ("toe", toe)) if j is not None})
        elbows = _named(sk, parsed, "elbow", side)
        if elbows:
            elbow = min(elbows, key=lambda j: len(sk.ancestors(j)))
            found[f"{side}_elbow"] = elbow
            shoulder = _first_real(sk, parsed, sk.ancestors(elbow))  # the upper-arm joint
            wrist = _pick(sk, parsed, "wrist", side, sk.descendants(elbow))
            found.update({f"{side}_{k}": j for k, j in
                          (("shoulder", shoulder), ("wrist", wrist)) if j is not None})
    heads = _named(sk, parsed, "head", None)
    if heads:
        found["head"] = heads[0]
    else:
        necks = _named(sk, parsed, "neck", None)
        if necks:
            found["head"] = (sk.descendants(necks[0]) or necks)[-1]
    return {k: sk.names[j] for k, j in found.items()}


def _path(sk: Skeleton, top: int, leaf: int) -> list[int]:
    """Joints strictly below ``top`` down to ``leaf``, top first."""
    path = [leaf]
    while sk.parents[path[-1]] not in (top, -1):
        path.append(sk.parents[path[-1]])
    return path[::-1]


def map_by_geometry(sk: Skeleton) -> dict[str, str]:
    """Keypoints from the rest pose alone (Z-up metres): feet lowest, hands widest."""
    leaves = sk.leaves()
    if len(leaves) < 5:
        return {}
    z = sk.rest[:, 2]
    feet = sorted(leaves, key=lambda j: z[j])[:2]
    head = max(leaves, key=lambda j: z[j])
    forward = _forward(sk.rest[feet], sk.rest[[sk.parents[f] for f in feet]])
    left_dir = np.cross([0.0, 0.0, 1.0], forward)
    shared = [j for j in [feet[0], *sk.ancestors(feet[0])] if j in sk.ancestors(feet[1])]
    if not shared:
        return {}
    found: dict[str, int] = {"head": head}
    other = {feet[0]: feet[1], feet[1]: feet[0]}
    for foot in feet:
        chain = [j for j in _path(sk, shared[0], foot)
                 if j == foot or np.linalg.norm(sk.rest[j] - sk.rest[sk.parents[j]]) > 1e-6]
        if len(chain) < 4:
            return {}
        side = "left" if (sk.rest[foot] - sk.rest[other[foot]]) @ left_dir > 0 else "right"
        hip, ankle, toe = chain[0], chain[-2], chain[-1]
        middle = 0.5 * (z[hip] + z[ankle])
        knee = min(chain[1:-2], key=lambda j: abs(z[j] - middle))
        found.update({f"{side}_hip": hip, f"{side}_knee": knee, f"{side}_ankle": ankle,
                      f"{side}_toe": toe})
    legs = {j for f in feet for j in [f, *sk.ancestors(f)]}
    spine = set(sk.ancestors(head)) | {head}
    hands = sorted((j for j in leaves if j not in legs and j not in spine),
                   key=lambda j: -abs(sk.rest[j] @ left_dir))[:2]
    if len(hands) < 2:
        return {}
    for hand in hands:
        chain = [j for j in [hand, *sk.ancestors(hand)] if j not in spine][::-1]
        reach = np.abs((sk.rest[chain] - sk.rest[sk.parents[chain[0]]]) @ left_dir)
        total = float(reach.max())
        side = "left" if (sk.rest[hand] - sk.rest[head]) @ left_dir > 0 else "right"
        inner = [i for i, r in enumerate(reach) if r <= 0.4 * total]
        if not inner or total <= 0:
            return {}
        s = max(inner, key=lambda i: reach[i])
        outer = [i for i in range(s + 1, len(chain)) if reach[i] > reach[s]]
        if len(outer) < 2:
            return {}
        e = min(outer[:-1], key=lambda i: abs(reach[i] - 0.65 * total))
        w = min((i for i in outer if i > e), key=lambda i: abs(reach[i] - 0.93 * total))
        found.update({f"{side}_shoulder": chain[s], f"{side}_elbow": chain[e],
                      f"{side}_wrist": chain[w]})
    return {k: sk.names[j] for k, j in found.items()}


def _forward(toes: np.ndarray, ankles: np.ndarray) -> np.ndarray:
    """The horizontal direction the feet point in (the skeleton's facing), unit length."""
    d = (toes - ankles).mean(0)
    d[2] = 0.0
    norm = np.linalg.norm(d)
    return d / norm if norm > 1e-9 else np.array([0.0, -1.0, 0.0])


def check_mapping(sk: Skeleton, joints: dict[str, str], origin: str) -> list[str]:
    """Rest-pose problems of a mapping: legs must point down, left must be on the left."""
    idx = {k: sk.names.index(v) for k, v in joints.items()}
    p = sk.rest
    problems = []
    for side in ("left", "right"):
        hip, knee, ankle = (p[idx[f"{side}_{k}"]] for k in ("hip", "knee", "ankle"))
        if not hip[2] > knee[2] > ankle[2]:
            problems.append(f"the {side} leg does not point down in the rest pose "
                            f"(hip, knee, ankle heights {hip[2]:.2f}, {knee[2]:.2f}, "
                            f"{ankle[2]:.2f} m)")
    forward = _forward(p[[idx["left_toe"], idx["right_toe"]]],
                       p[[idx["left_ankle"], idx["right_ankle"]]])
    left_dir = np.cross([0.0, 0.0, 1.0], forward)
    for a, b in (("left_hip", "right_hip"), ("left_shoulder", "right_shoulder")):
        if (p[idx[a]] - p[idx[b]]) @ left_dir <= 0:
            problems.append(f"{joints[a]} is not left of {joints[b]} (facing from the toes)")
    return [f"{origin}: {m}" for m in problems]


def auto_map(sk: Skeleton, origin: str, partial: dict[str, str] | None = None
             ) -> tuple[SkeletonMap, str]:
    """The keypoint map of a skeleton, and how it was found ("names", "geometry", ...).

    ``partial`` (from --skeleton-map) wins over what is found; a keypoint nothing gives is
    one error listing what is missing and the joint names seen.
    """
    partial = dict(partial or {})
    bad = [v for v in partial.values() if v not in sk.names]
    if bad:
        raise ClipError(f"{origin}: the skeleton map names joints the file lacks: "
                        f"{', '.join(bad)}")
    tried = []
    for how, finder in (("names", map_by_names), ("geometry", map_by_geometry)):
        joints = {**finder(sk), **partial}
        if all(k in joints for k in MAPPED) and not check_mapping(sk, joints, origin):
            label = how if not partial else f"{how} + skeleton map"
            return SkeletonMap(f"auto ({label})", joints), label
        tried.append(joints)
    named = tried[0]  # what the names give explains a failure best
    missing = [k for k in MAPPED if k not in named]
    if missing:
        raise ClipError(f"{origin}: cannot find keypoints {', '.join(missing)} (joints: "
                        f"{', '.join(sk.names)}); pass --skeleton-map FILE.json naming them")
    raise ClipError("; ".join(check_mapping(sk, named, origin))
                    + "; pass --skeleton-map FILE.json to fix the mapping")
