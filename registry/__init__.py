"""Zenoh-backed registry of live agents."""
