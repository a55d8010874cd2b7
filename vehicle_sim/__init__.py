"""Simulated multirotors that speak MAVLink over UDP."""
