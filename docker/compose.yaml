# The planning service with its SQLite ledger on a named volume.
#
#     docker compose -f docker/compose.yaml up --build -d
#     curl -s localhost:8000/readyz
#
# API key (optional): `export ROADHEADER_API_KEY=...` before `up`, and every /v1 request then
# needs `Authorization: Bearer KEY` or `X-API-Key: KEY`. Unset in the shell, the variable is not
# set in the container either, and the API is open. Never set it to an empty string: the service
# takes that as a configured (empty) key.
name: roadheader

services:
  roadheader:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: roadheader-planner:latest
    ports:
      - "8000:8000"
    environment:
      - ROADHEADER_DATABASE_PATH=/data/roadheader.sqlite3
      - ROADHEADER_SOLVER_WORKERS=2
      - ROADHEADER_LOG_LEVEL=INFO
      - ROADHEADER_API_KEY  # no value: taken from the shell when set there, else left unset
    volumes:
      - roadheader-data:/data
    restart: unless-stopped
    init: true  # a minimal init as PID 1: signals forwarded, solver processes reaped
    stop_grace_period: 20s

volumes:
  roadheader-data:
