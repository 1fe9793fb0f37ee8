"""Clips domain."""
