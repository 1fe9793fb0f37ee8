"""Bringing annotations in from other tools, and taking them out to them."""
