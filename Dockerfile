# MotionScribe web service and worker (docker-compose.yml runs both against PostgreSQL).
FROM python:3.11-slim AS deps

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# Exactly the locked dependencies, each file checked against its hash, in their own layer
# (rebuilt only when the lock changes). The lock includes setuptools, which builds the wheel.
COPY requirements/service.txt /tmp/requirements.txt
RUN pip install --require-hashes -r /tmp/requirements.txt && rm /tmp/requirements.txt

# Build the wheel the operator would install: templates, static files and migrations inside,
# built with the locked setuptools (no build isolation, so nothing unlocked is fetched).
FROM deps AS wheel
WORKDIR /src
COPY . .
RUN pip wheel --no-deps --no-build-isolation --wheel-dir /dist .

FROM deps

ENV MOTIONSCRIBE_DATA_DIR=/data \
    MOTIONSCRIBE_ENVIRONMENT=production \
    NUMBA_CACHE_DIR=/tmp/numba-cache

# The wheel alone (--no-deps) and pip check that it and the lock agree. Nothing of the source
# tree stays in the image: the service runs from site-packages, as it would from any wheel install.
COPY --from=wheel /dist/ /tmp/dist/
RUN pip install --no-deps /tmp/dist/motionscribe-*.whl \
    && pip check \
    && rm -rf /tmp/dist \
    && python -c "import app.main, worker.main" \
    && useradd --system --uid 10001 --create-home motionscribe \
    && mkdir -p /data \
    && chown motionscribe /data

USER motionscribe
WORKDIR /home/motionscribe
VOLUME ["/data"]
EXPOSE 8000
CMD ["motionscribe", "serve", "--host", "0.0.0.0", "--port", "8000", "--no-worker"]
