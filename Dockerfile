# UAS Cooperative Control Test Bed — container image.
# Build: docker build -t uastb .    Run: docker run --rm -p 8000:8000 -v uastb-data:/app/data uastb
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

# The portal with a Kabul session running over the managed Prosody; accounts in /app/data.
# Headless instead: docker run … uastb simulate scenarios/kabul.xml --out runs/kabul
EXPOSE 8000
VOLUME ["/app/data"]
CMD ["uastb", "serve", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "data"]
