"""Typed messages of the negotiation protocol (SPEC section 5)."""
