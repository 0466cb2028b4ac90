"""The exit codes of every Vantage process, the CLI's and the agents' alike (README, "Exit codes")."""

EXIT_OK = 0
"""Converged (a search: every searcher ended); any other command: done."""
EXIT_INPUT = 2
"""Bad input, found before anything started: one line, file, field and problem."""
EXIT_UNCONVERGED = 3
"""Stopped at negotiation.max_rounds or timeout_s, or ended on an arrangement that breaks the invariants."""
EXIT_INFRA = 4
"""The bus, a service of the session or the file system failed (an agent's router is gone, say)."""
EXIT_INTERRUPTED = 130
"""SIGINT: what a shell shows for it."""
EXIT_BROKEN_PIPE = 128 + 13
"""Its stdout's reader went away: what a shell reports for a tool SIGPIPE ends."""
EXIT_TERMINATED = 128 + 15
"""SIGTERM to a run, a sweep or a bench: it stopped every child on the way out."""
