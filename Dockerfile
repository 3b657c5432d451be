# Observa service image: slim Python, non-root, the store on a volume.
# The install steps are the ones .ci/run proves on a fresh machine (pip upgrade, `pip install .`).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /src
COPY pyproject.toml README.md ./
COPY core ./core
COPY app ./app
# EXTRAS: optional dependency groups, e.g. "[postgres]" (compose.yaml: PostgreSQL and workers).
ARG EXTRAS=""
RUN python3 -m pip install --upgrade pip \
 && python3 -m pip install ".${EXTRAS}" \
 && rm -rf /src/build

# An unprivileged user owning only the data directory (the SQLite store lives there).
RUN useradd --system --uid 10001 --create-home --home-dir /home/observa observa \
 && mkdir -p /data \
 && chown observa:observa /data
USER observa
WORKDIR /home/observa

ENV OBSERVA_DATABASE_URL=sqlite:////data/observa.db
VOLUME ["/data"]
EXPOSE 8000

HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
  CMD ["python3", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status == 200 else 1)"]

# Inside the container the service listens on every interface; publish it with -p.
CMD ["observa", "serve", "--host", "0.0.0.0", "--port", "8000"]
