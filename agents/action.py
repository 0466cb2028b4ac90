"""The action mechanism (thesis 4.5.2): the interface between decisions and the camera's mover."""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field


class ActionMechanism(ABC):
    @abstractmethod
    def move_to(self, position, look_at) -> None:
        """Command the camera to a pose (position and the point it looks at, metres)."""

    @abstractmethod
    def finish(self, agent_id: str) -> str:
        """The final pose, told to whoever positions the camera; returns the line told."""


@dataclass
class SimulatedMechanism(ActionMechanism):
    """Records the motion and prints the final pose for a human operator."""

    path: list[tuple[tuple[float, ...], tuple[float, ...]]] = field(default_factory=list)

    def move_to(self, position, look_at) -> None:
        self.path.append((tuple(map(float, position)), tuple(map(float, look_at))))

    def finish(self, agent_id: str) -> str:
        if not self.path:
            return f"POSE {agent_id} none"
        position, look_at = self.path[-1]
        line = (f"POSE {agent_id} position {' '.join(f'{v:.4f}' for v in position)} "
                f"look_at {' '.join(f'{v:.4f}' for v in look_at)} moves {len(self.path)}")
        print(line, flush=True)
        return line
