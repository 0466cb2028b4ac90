"""Camera agents: one OS process per camera (thesis figure 4.4)."""
