"""What a planner can say of a scenario besides an arrangement (kept apart: the CLI imports it for every
command, and it must not bring scipy or HiGHS with it)."""


class NoArrangement(Exception):
    """No arrangement of every camera free of conflicts was found: proven by the exact optimum, or met by
    a heuristic that blocked its own last cameras. Not a failure of the solver: the scenario asks for
    more cameras than its rooms hold apart."""
