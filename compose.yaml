# Observa on more than one machine's worth of processes: PostgreSQL (store and job queue), the
# HTTP API (`observa serve`, scale it: `docker compose up --scale api=2`, behind your proxy),
# and job workers (`observa worker`, scale them the same way). See docs/deploy.md.
# The one-command start without any of this stays `observa serve` (SQLite, in-process jobs).
name: observa

x-observa-env: &observa-env
  OBSERVA_DATABASE_URL: postgresql+psycopg://observa:${POSTGRES_PASSWORD:-observa}@postgres:5432/observa
  OBSERVA_QUEUE: procrastinate
  OBSERVA_API_KEY: ${OBSERVA_API_KEY:-}
  OBSERVA_ENGINE_WORKERS: "2"
  OBSERVA_STALLED_AFTER_S: "30"
  OBSERVA_SHUTDOWN_GRACE_S: "20"

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: observa
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-observa}
      POSTGRES_DB: observa
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "observa", "-d", "observa"]
      interval: 5s
      timeout: 5s
      retries: 12

  api:
    build:
      context: .
      args:
        EXTRAS: "[postgres]"
    image: observa:postgres
    command: ["observa", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment: *observa-env
    ports:
      - "8000:8000"
    depends_on:
      postgres:
        condition: service_healthy
    stop_grace_period: 30s

  worker:
    build:
      context: .
      args:
        EXTRAS: "[postgres]"
    image: observa:postgres
    command: ["observa", "worker"]
    environment: *observa-env
    depends_on:
      postgres:
        condition: service_healthy
      api:
        condition: service_started
    # Jobs are stopped and queued again after OBSERVA_SHUTDOWN_GRACE_S; leave time for that.
    stop_grace_period: 30s
    healthcheck:
      disable: true

volumes:
  postgres-data:
