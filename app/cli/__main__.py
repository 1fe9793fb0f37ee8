"""``python -m app.cli``: the ``motionscribe`` command."""

from app.cli.main import main

raise SystemExit(main())
