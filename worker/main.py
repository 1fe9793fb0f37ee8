"""The worker process: claim jobs from the database and run them (to be filled in)."""

from __future__ import annotations


def main() -> int:
    raise SystemExit("worker not implemented yet")


if __name__ == "__main__":
    raise SystemExit(main())
