# UAS Cooperative Control Test Bed — container image.
# Build: docker build -t uastb .    Run: docker run --rm -v "$PWD/runs:/app/runs" uastb
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 DEBIAN_FRONTEND=noninteractive
# prosody: the managed XMPP server the agents talk through (started by uastb itself, not as a service)
RUN apt-get update -qq \
    && apt-get install -y -qq --no-install-recommends prosody \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY pyproject.toml README.md ./
COPY server ./server
RUN pip install --no-cache-dir uv \
    && uv pip install --system --no-cache -e .
COPY scenarios ./scenarios
COPY xml_routes ./xml_routes
COPY web ./web

# Headless Kabul mission by default; outputs land in /app/runs/kabul.
CMD ["uastb", "simulate", "scenarios/kabul.xml", "--out", "runs/kabul"]
