"""Running a session: its processes (bus, scene server, agents), the trace recorder, joining cameras,
injected process faults, and the bench harness that runs every method on the bundled scenarios."""
