# The gearmon image: every node (`gearmon sim|monitor|alarms|record|...`) from one image.
# Built by compose.yaml (`docker compose build`); the router is the official eclipse/zenoh image.
FROM python:3.11-slim
WORKDIR /opt/gearmon
COPY pyproject.toml README.md ./
# Every package of pyproject.toml's [tool.setuptools] list (tests/test_compose.py checks it).
COPY gearmodel gearmodel
COPY diagnostics diagnostics
COPY schemas schemas
COPY services services
COPY study study
# The folders compose.yaml mounts named volumes on exist in the image, owned by the gearmon user:
# Docker fills a new named volume from them, ownership included, so the nodes (uid 10001) can write
# their state and recordings there. Without them Docker makes the volume root-owned.
RUN pip install --no-cache-dir . \
    && useradd --system --uid 10001 gearmon \
    && mkdir -p /data/state /data/recordings \
    && chown -R 10001:10001 /data
USER 10001
WORKDIR /data
ENTRYPOINT ["gearmon"]
