# MotionScribe web service and worker (docker-compose.yml runs both against PostgreSQL).
FROM python:3.11-slim AS wheel

# Build the wheel the operator would install: templates, static files and migrations inside.
WORKDIR /src
COPY . .
RUN pip install --no-cache-dir --disable-pip-version-check "build>=1.2" \
    && python -m build --wheel --outdir /dist .

FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MOTIONSCRIBE_DATA_DIR=/data \
    MOTIONSCRIBE_ENVIRONMENT=production \
    NUMBA_CACHE_DIR=/tmp/numba-cache

# Dependencies in their own layer, rebuilt only when pyproject.toml changes; then the wheel
# alone (--no-deps), and pip check that the two agree. Nothing of the source tree stays in
# the image: the service runs from site-packages, as it would from any wheel install.
COPY pyproject.toml /tmp/pyproject.toml
RUN python -c "import tomllib; print('\n'.join(tomllib.load(open('/tmp/pyproject.toml', 'rb'))['project']['dependencies']))" > /tmp/requirements.txt \
    && pip install -r /tmp/requirements.txt \
    && rm /tmp/pyproject.toml /tmp/requirements.txt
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
