"""Synthetic world and robot client that drives the real HTTP API."""
