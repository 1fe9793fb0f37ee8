"""Every table, for the tools that need the whole schema at once (Alembic, the worker, tests).

The domains import ``Base`` from ``app.db``; ``app.db`` imports no domain, so this registry is
the one place that knows them all. Importing it registers every table on ``Base.metadata``.
"""

from __future__ import annotations

import app.annotation.models  # noqa: F401
import app.clips.models  # noqa: F401
import app.jobs.models  # noqa: F401
import app.ratelimit  # noqa: F401  (its counter table)
import app.stats.models  # noqa: F401
import app.training.models  # noqa: F401
import app.users.models  # noqa: F401
from app.db import Base

metadata = Base.metadata
