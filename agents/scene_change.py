"""What a camera's beliefs become at a new scene revision (scene/revision.py): its tables are the revised
ones, and what it held in the old numbering is read again in the new one. Plain functions, no I/O: the
negotiation core applies them (agents/negotiation_core.py, ``scene_changed``)."""
from __future__ import annotations

import numpy as np

from agents.knowledge import KnowledgeBase
from agents.mental_model import Intention, MentalModel
from scene.types import FloatArray, IntArray

SAME_PLACE_M = 1e-9


def action_at(kb: KnowledgeBase, position: FloatArray, target: str) -> int | None:
    """The action of ``kb`` at ``position`` (3,) metres, looking at ``target``; None if that viewpoint is no
    candidate any more (an object stands there now) or that target is gone."""
    if target not in kb.targets.names:
        return None
    at = np.flatnonzero(np.linalg.norm(kb.candidates - np.asarray(position), axis=1) <= SAME_PLACE_M)
    if not len(at):
        return None
    return int(at[0]) * len(kb.targets.names) + kb.targets.target_index(target)


def reread(model: MentalModel, tables: dict[str, KnowledgeBase], kb: KnowledgeBase) -> MentalModel:
    """The mental model in the revision of ``kb``'s target set: the intention of a peer whose table is held
    (``tables``, by camera) read again from it at the same place (nothing inspected if that place or target
    is gone); the others' kept (in thesis mode their FVLs carry their bits: they send them anew)."""
    targets = kb.targets
    revised = MentalModel(targets.n_vertices, targets.n_faces, model.peers, model.terminated)
    for peer, state in model.peers.items():
        intention = state.intention
        if intention is None or peer not in tables:
            continue
        table = tables[peer]
        action = action_at(table, intention.position, intention.target)
        state.intention = Intention(intention.position, intention.target,
                                    _ids(table.reported_vertices, action), _ids(table.facets_of, action))
    return revised


def _ids(of_action, action: int | None) -> IntArray:
    return np.zeros(0, dtype=np.int32) if action is None else np.asarray(of_action(action), dtype=np.int32)
