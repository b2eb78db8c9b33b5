"""Frames of the numpy MPE (``rllib_mappg.envs.vector_mpe``) drawn as mpe2 draws them.

mpe2's ``SimpleEnv.draw`` (pygame) fills a 700 x 700 white screen, centres the view
on the origin with the camera range ``max |position|`` over all entities (x 0.9 to
keep entities inside), flips y, and draws each entity, agents first, as a disc of
radius ``size * 350`` px in ``colour * 200`` with a 1 px black border. This module
draws the same discs with numpy alone, so the numpy backend renders without pygame
and a frame of it lines up with mpe2's frame of the same state (tested pixel by
pixel away from the discs' edges). mpe2 also prints the speaking agents' messages
as text; these frames do not.
"""

from __future__ import annotations

import numpy as np

__all__ = ["entity_colours", "entity_sizes", "draw_frame", "FRAME_SIZE"]

#: Width = height of a frame in pixels (mpe2's screen).
FRAME_SIZE = 700

_SPREAD_AGENT = np.array([0.35, 0.35, 0.85])
_GREY = np.array([0.25, 0.25, 0.25])
_SL_LANDMARKS = np.array([[0.65, 0.15, 0.15], [0.15, 0.65, 0.15], [0.15, 0.15, 0.65]])
_REF_LANDMARKS = np.array([[0.75, 0.25, 0.25], [0.25, 0.75, 0.25], [0.25, 0.25, 0.75]])


def entity_colours(scenario: str, n_agents: int, n_landmarks: int, goal: np.ndarray) -> np.ndarray:
    """[entities, 3] colours in [0, 1] of one sub-env, agents then landmarks, as mpe2's
    ``reset_world`` sets them (``goal``: that sub-env's row of ``VectorMPEWorld.goal``)."""
    if scenario == "simple_spread_v3":
        return np.concatenate([np.tile(_SPREAD_AGENT, (n_agents, 1)), np.tile(_GREY, (n_landmarks, 1))])
    if scenario == "simple_speaker_listener_v4":
        # The listener (the speaker's goal_a) wears its goal landmark's colour, lightened.
        listener = _SL_LANDMARKS[int(goal[0])] + 0.45
        return np.concatenate([[_GREY, listener], _SL_LANDMARKS])
    # Reference: agent i's goal_a is the other agent, coloured as i's goal landmark.
    agents = [_REF_LANDMARKS[int(goal[1])], _REF_LANDMARKS[int(goal[0])]]
    return np.concatenate([agents, _REF_LANDMARKS])


def entity_sizes(scenario: str, n_agents: int, n_landmarks: int) -> np.ndarray:
    """[entities] radii in world units (mpe2's ``entity.size``)."""
    agent, landmark = {"simple_spread_v3": (0.15, 0.05), "simple_speaker_listener_v4": (0.075, 0.04),
                       "simple_reference_v3": (0.05, 0.05)}[scenario]
    return np.concatenate([np.full(n_agents, agent), np.full(n_landmarks, landmark)])


def draw_frame(pos: np.ndarray, colours: np.ndarray, sizes: np.ndarray,
               size: int = FRAME_SIZE) -> np.ndarray:
    """An RGB frame, uint8 [size, size, 3], of entities at ``pos`` [E, 2] (world units)."""
    frame = np.full((size, size, 3), 255, np.uint8)
    cam_range = float(np.max(np.abs(pos))) or 1.0
    half = size // 2
    # mpe2 computes (x / cam) * width // 2 * 0.9: the floor division comes before 0.9.
    xs = np.floor(pos[:, 0] / cam_range * size / 2) * 0.9 + half
    ys = np.floor(-pos[:, 1] / cam_range * size / 2) * 0.9 + half
    cols = np.arange(size) + 0.5
    for x, y, colour, radius in zip(xs, ys, colours, sizes * 350.0):
        x0, x1 = max(int(x - radius) - 1, 0), min(int(x + radius) + 2, size)
        y0, y1 = max(int(y - radius) - 1, 0), min(int(y + radius) + 2, size)
        if x0 >= x1 or y0 >= y1:
            continue
        dist = np.hypot(cols[None, x0:x1] - x, cols[y0:y1, None] - y)
        patch = frame[y0:y1, x0:x1]
        patch[dist <= radius] = np.clip(colour * 200, 0, 255).astype(np.uint8)
        patch[(dist <= radius) & (dist > radius - 1)] = 0
    return frame
