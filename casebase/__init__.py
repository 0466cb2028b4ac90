"""Per-agent case bases for case-based learning (thesis 4.9)."""
