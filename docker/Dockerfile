# syntax=docker/dockerfile:1
# hullskel: the HTTP API by default; the same image runs a Dask scheduler or worker when given
# another command (docker/compose.yaml).  Configuration is by environment only (HULLSKEL_*).
ARG PYTHON_IMAGE=python:3.11-slim-bookworm

# ---- build: the project's wheel and a wheelhouse of its dependencies (needs the network)
FROM ${PYTHON_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY pyproject.toml README.md ./
COPY service ./service
COPY worker ./worker
RUN pip wheel --no-cache-dir --wheel-dir /wheels ".[dask]"

# ---- runtime: installed from the wheelhouse only, no compiler, no sources, not root
FROM ${PYTHON_IMAGE} AS runtime
ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
# The wheelhouse holds exactly the versions resolved in the build stage: that is the pin.
# hadolint ignore=DL3013
RUN --mount=type=bind,from=build,source=/wheels,target=/wheels \
    pip install --no-cache-dir --no-index --find-links=/wheels "hullskel[dask]" \
    && useradd --system --uid 10001 --user-group --create-home --home-dir /home/hullskel hullskel \
    && mkdir -p /data /var/cache/hullskel/numba \
    && chown -R hullskel:hullskel /data /var/cache/hullskel
COPY --chmod=0755 docker/entrypoint.sh /usr/local/bin/hullskel-entrypoint

# Numba's cache is written at start, not baked in: a cache built on another CPU is ignored.
ENV NUMBA_CACHE_DIR=/var/cache/hullskel/numba \
    HULLSKEL_HOST=0.0.0.0 \
    HULLSKEL_PORT=8000 \
    HULLSKEL_DATA_DIR=/data \
    HULLSKEL_LOG_JSON=true

USER 10001:10001
WORKDIR /home/hullskel
VOLUME ["/data"]
EXPOSE 8000

# Liveness only (readiness, i.e. warmed-up workers, is /readyz); the port follows HULLSKEL_PORT.
HEALTHCHECK --interval=15s --timeout=5s --start-period=120s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request as u; u.urlopen('http://127.0.0.1:%s/healthz' % os.environ.get('HULLSKEL_PORT', '8000'), timeout=4)"]

ENTRYPOINT ["hullskel-entrypoint"]
CMD ["hullskel", "serve"]
