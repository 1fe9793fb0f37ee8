"""Annotation domain."""
