"""The rerun view of a negotiation: scene, candidates, intentions, messages and final camera views."""
