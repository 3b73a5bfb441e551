"""The VO map: keyframes and map points in V, stored as growable arrays (no per-point objects).

A keyframe holds its pose ``T_CW`` (V to camera), its features and, per keypoint, the id of the
map point it observes (-1 for none). Map points hold position in V, a descriptor (of the latest
keyframe that observed them), observation counts and the visible/found counters of ORB-SLAM's
culling. Bounds on keyframes and points (the paper's modified ORB-SLAM) are enforced by the mapper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .features import Features


@dataclass
class Keyframe:
    id: int
    frame_index: int
    t_s: float
    T_CW: np.ndarray
    feats: Features
    mp_ids: np.ndarray  # (N,) int, -1 where the keypoint observes no map point

    def observed(self) -> tuple[np.ndarray, np.ndarray]:
        """(keypoint indices, map point ids) of this keyframe's observations."""
        kp = np.flatnonzero(self.mp_ids >= 0)
        return kp, self.mp_ids[kp]


class Map:
    """Map points and keyframes of one VO segment (one frame V, one scale)."""

    def __init__(self, capacity: int = 4096) -> None:
        self.p_W = np.zeros((capacity, 3))
        self.desc = np.zeros((capacity, 32), np.uint8)
        self.alive = np.zeros(capacity, bool)
        self.n_obs = np.zeros(capacity, np.int32)
        self.n_visible = np.zeros(capacity, np.int32)
        self.n_found = np.zeros(capacity, np.int32)
        self.first_kf = np.zeros(capacity, np.int32)
        self.last_seen = np.zeros(capacity, np.int64)
        self.octave = np.zeros(capacity, np.int32)  # level of the reference observation
        self.ref_dist = np.ones(capacity)  # distance from the reference keyframe's centre [VO units]
        self.size = 0  # ids used so far (alive or not)
        self.keyframes: dict[int, Keyframe] = {}
        self.next_kf_id = 0

    # ------------------------------------------------------------------ points
    def _grow(self, need: int) -> None:
        cap = len(self.alive)
        if need <= cap:
            return
        new = max(need, 2 * cap)
        for name in ("p_W", "desc", "alive", "n_obs", "n_visible", "n_found", "first_kf", "last_seen", "octave",
                     "ref_dist"):
            old = getattr(self, name)
            arr = np.zeros((new,) + old.shape[1:], old.dtype)
            arr[:cap] = old
            setattr(self, name, arr)

    def add_points(self, p_W: np.ndarray, desc: np.ndarray, octave: np.ndarray, centre_W: np.ndarray, kf_id: int,
                   frame_index: int) -> np.ndarray:
        """New points seen at ``octave`` from a keyframe centred at ``centre_W``; returns their ids."""
        n = len(p_W)
        self._grow(self.size + n)
        ids = np.arange(self.size, self.size + n)
        self.p_W[ids] = p_W
        self.desc[ids] = desc
        self.alive[ids] = True
        self.n_obs[ids] = 0
        self.n_visible[ids] = 1
        self.n_found[ids] = 1
        self.first_kf[ids] = kf_id
        self.last_seen[ids] = frame_index
        self.octave[ids] = octave
        self.ref_dist[ids] = np.maximum(np.linalg.norm(p_W - centre_W, axis=1), 1e-9)
        self.size += n
        return ids

    def set_reference(self, ids: np.ndarray, desc: np.ndarray, octave: np.ndarray, centre_W: np.ndarray) -> None:
        """The latest keyframe observation becomes the points' reference (descriptor, scale level)."""
        self.desc[ids] = desc
        self.octave[ids] = octave
        self.ref_dist[ids] = np.maximum(np.linalg.norm(self.p_W[ids] - centre_W, axis=1), 1e-9)

    def alive_ids(self) -> np.ndarray:
        return np.flatnonzero(self.alive[: self.size])

    @property
    def n_points(self) -> int:
        return int(self.alive[: self.size].sum())

    def remove_points(self, ids: np.ndarray) -> None:
        ids = np.asarray(ids, dtype=int)
        if len(ids) == 0:
            return
        self.alive[ids] = False
        for kf in self.keyframes.values():
            m = kf.mp_ids >= 0
            dead = m.copy()
            dead[m] = ~self.alive[kf.mp_ids[m]]
            kf.mp_ids[dead] = -1
        self.n_obs[ids] = 0

    # ------------------------------------------------------------------ keyframes
    def add_keyframe(self, frame_index: int, t_s: float, T_CW: np.ndarray, feats: Features, mp_ids: np.ndarray) -> Keyframe:
        kf = Keyframe(self.next_kf_id, frame_index, t_s, T_CW.copy(), feats, mp_ids.copy())
        self.next_kf_id += 1
        self.keyframes[kf.id] = kf
        kp, ids = kf.observed()
        np.add.at(self.n_obs, ids, 1)
        centre = -kf.T_CW[:3, :3].T @ kf.T_CW[:3, 3]
        self.set_reference(ids, feats.desc[kp], feats.octave[kp], centre)
        return kf

    def add_observation(self, kf: Keyframe, kp_idx: np.ndarray, mp_ids: np.ndarray) -> None:
        free = kf.mp_ids[kp_idx] < 0
        kp_idx, mp_ids = kp_idx[free], mp_ids[free]
        kf.mp_ids[kp_idx] = mp_ids
        np.add.at(self.n_obs, mp_ids, 1)

    def remove_observations(self, kf: Keyframe, kp_idx: np.ndarray) -> None:
        ids = kf.mp_ids[kp_idx]
        ok = ids >= 0
        np.add.at(self.n_obs, ids[ok], -1)
        kf.mp_ids[kp_idx[ok]] = -1
        orphan = ids[ok][self.n_obs[ids[ok]] <= 0]
        self.remove_points(np.unique(orphan))

    def remove_keyframe(self, kf_id: int) -> None:
        kf = self.keyframes.pop(kf_id)
        kp, ids = kf.observed()
        np.add.at(self.n_obs, ids, -1)
        self.remove_points(np.unique(ids[self.n_obs[ids] <= 0]))

    def keyframe_list(self) -> list[Keyframe]:
        return [self.keyframes[k] for k in sorted(self.keyframes)]
