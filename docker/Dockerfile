# The roadheader planning service: uvicorn api.main:app on port 8000, sessions in SQLite on /data.
#
# Build from the repository root (the build context is the whole repository):
#     docker build -f docker/Dockerfile -t roadheader-planner .
#     docker run -p 8000:8000 -v roadheader-data:/data roadheader-planner
# or `docker compose -f docker/compose.yaml up --build` (docs/api.md, "Deploying").
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# An unprivileged user that owns the data directory (the volume's mount point). The ownership
# is set before VOLUME, so a new named volume starts out owned by that user.
RUN groupadd --system --gid 10001 roadheader \
    && useradd --system --uid 10001 --gid roadheader --create-home \
        --home-dir /home/roadheader --shell /usr/sbin/nologin roadheader \
    && mkdir -p /data \
    && chown roadheader:roadheader /data

# Install the package (and its dependencies, all binary wheels: casadi, shapely, numpy, ...)
# from the build context; only what the package needs is copied (see /.dockerignore).
WORKDIR /src
COPY pyproject.toml README.md ./
COPY planner ./planner
COPY api ./api
COPY client/roadheader_client ./client/roadheader_client
RUN pip install . \
    && rm -rf /src/build /src/*.egg-info

# Run from a directory without sources, so the installed package (with its data files, the
# plan viewer) is what runs.
WORKDIR /home/roadheader
USER roadheader

ENV ROADHEADER_DATABASE_PATH=/data/roadheader.sqlite3
VOLUME ["/data"]
EXPOSE 8000

# /livez answers from the event loop alone; curl is not in the slim image, python is.
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/livez', timeout=4).status == 200 else 1)"]

# --lifespan on: if the app cannot start (bad ROADHEADER_* settings, unwritable /data), uvicorn
# exits instead of serving 500s, and the restart policy sees it.
CMD ["uvicorn", "api.main:app", "--host", "0.0.0.0", "--port", "8000", "--lifespan", "on"]
