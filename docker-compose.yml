# PostgreSQL + the web service + one background worker.
#
#   MOTIONSCRIBE_SECRET_KEY=$(python -c 'import secrets; print(secrets.token_urlsafe(32))') \
#   POSTGRES_PASSWORD=... docker compose up -d --build
#   docker compose exec web motionscribe users create admin --role admin --token
#
# The web service applies the migrations when it starts; the worker waits until web is ready
# (GET /readyz: database reachable, schema at head, templates installed, active model loads).
# Clips, renders and model files live in the shared "media" volume (/data in both containers).
# POSTGRES_PASSWORD goes into a URL: keep it to letters, digits and "-._~" or percent-encode it.

x-motionscribe: &motionscribe
  build: .
  image: motionscribe:latest
  restart: unless-stopped
  environment:
    DATABASE_URL: postgresql+psycopg://motionscribe:${POSTGRES_PASSWORD:-motionscribe}@db:5432/motionscribe
    MOTIONSCRIBE_ENVIRONMENT: production
    MOTIONSCRIBE_SECRET_KEY: ${MOTIONSCRIBE_SECRET_KEY:?set MOTIONSCRIBE_SECRET_KEY to a long random value}
    MOTIONSCRIBE_DATA_DIR: /data
    # The names browsers and clients reach the web container by (a proxy's public name too).
    MOTIONSCRIBE_ALLOWED_HOSTS: ${MOTIONSCRIBE_ALLOWED_HOSTS:-localhost,127.0.0.1}
  volumes:
    - media:/data

services:
  db:
    image: postgres:16
    restart: unless-stopped
    environment:
      POSTGRES_USER: motionscribe
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-motionscribe}
      POSTGRES_DB: motionscribe
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      # Over TCP: the image's first-boot init server listens on the socket only, so a socket
      # check would pass before the real server is up.
      test: ["CMD-SHELL", "pg_isready -h 127.0.0.1 -U motionscribe -d motionscribe"]
      interval: 5s
      timeout: 5s
      retries: 12

  web:
    <<: *motionscribe
    command: ["motionscribe", "serve", "--host", "0.0.0.0", "--port", "8000", "--no-worker"]
    ports:
      - "${MOTIONSCRIBE_PORT:-8000}:8000"
    depends_on:
      db:
        condition: service_healthy
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=3)"
      interval: 10s
      timeout: 5s
      retries: 6
      start_period: 20s

  worker:
    <<: *motionscribe
    command: ["motionscribe", "worker"]
    # Restarted whenever it exits unless stopped by hand (a crash, the database going away);
    # SIGTERM gives the running job its 5 s grace before the job is handed back to the queue.
    restart: unless-stopped
    stop_grace_period: 15s
    depends_on:
      db:
        condition: service_healthy
      web:
        condition: service_healthy

volumes:
  pgdata:
  media:
