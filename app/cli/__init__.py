"""The ``motionscribe`` command, one module per kind of work.

``main`` assembles the commands and runs one; ``options`` holds what several commands share (-v,
-q, --log-format, --data-dir); ``learning`` trains, describes and evaluates on files; ``data``
exports and imports the service's dataset and makes the demo; ``processes`` runs the web service
and the worker and migrates the database; ``users`` manages users and API tokens.

This file imports nothing: the commands import ``options``, which runs this file first, so an
import of a command here would close a cycle (tests/test_architecture.py).
"""
