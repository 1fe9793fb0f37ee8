# MotionScribe web service and worker (docker-compose.yml runs both against PostgreSQL).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MOTIONSCRIBE_DATA_DIR=/data \
    MOTIONSCRIBE_ENVIRONMENT=production \
    NUMBA_CACHE_DIR=/tmp/numba-cache

WORKDIR /srv/motionscribe

# Dependencies in their own layer, rebuilt only when pyproject.toml changes: install the project
# with empty packages, then bring in the source. The install is editable (pip install -e .)
# because the service reads alembic.ini, migrations/, templates/ and static/ from beside the
# app package, which a plain wheel install into site-packages would leave behind.
COPY pyproject.toml README.md ./
RUN mkdir app worker \
    && touch app/__init__.py worker/__init__.py \
    && pip install -e . \
    && rm -rf app worker
COPY . .
# The source tree stays root-owned and read-only to the service; numba caches its compiled
# kernels in NUMBA_CACHE_DIR instead of next to the source.
RUN python -c "import app.main, worker.main" \
    && useradd --system --uid 10001 --create-home motionscribe \
    && mkdir -p /data \
    && chown motionscribe /data

USER motionscribe
VOLUME ["/data"]
EXPOSE 8000
CMD ["motionscribe", "serve", "--host", "0.0.0.0", "--port", "8000", "--no-worker"]
