# syntax=docker/dockerfile:1
#
# FlutterWatch service image: one image for every role (predict, simulate, monitor, replay,
# recover); the role is the command given to the `flutterwatch` entrypoint.
#
# Build from the repository root (the build context must be the repository, not docker/):
#     docker build -f docker/Dockerfile -t flutterwatch:0.2.0 .
# or let compose build it: `docker compose -f docker/compose.yaml build`.
#
# Size: the rerun-sdk wheel is large (~280 MB, it carries the native viewer binary) and pulls
# pyarrow; with numpy/scipy/matplotlib expect an image of roughly 700-800 MB. The viewer
# binary is also what the optional `viewer` compose service runs, so it is not dead weight.
#
# Nothing here reads ../shared or any secret: the BAH wing model is committed at
# models/bah_wing.json, TLS keys and certificates are mounted at run time (docs/deploy.md).

# Base pinned by tag to the interpreter the test suite runs on (CPython 3.11.7). For a
# bit-for-bit repeatable base, pin the digest as well, e.g.
#     FROM python:3.11.7-slim-bookworm@sha256:<digest from `docker buildx imagetools inspect`>
ARG PYTHON_IMAGE=python:3.11.7-slim-bookworm

# ---- build stage: the project's wheel (pure Python) ------------------------------------------
FROM ${PYTHON_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY docker/build-requirements.lock /tmp/build-requirements.lock
RUN pip install --no-deps -r /tmp/build-requirements.lock
COPY pyproject.toml README.md ./
COPY LICENSE ./
COPY flutterwatch ./flutterwatch
COPY predictor ./predictor
COPY simulator ./simulator
COPY identify ./identify
COPY service ./service
COPY replay ./replay
COPY campaign ./campaign
COPY models ./models
RUN pip wheel --no-deps --no-build-isolation --wheel-dir /wheels .

# ---- runtime stage ---------------------------------------------------------------------------
FROM ${PYTHON_IMAGE}
LABEL org.opencontainers.image.title="flutterwatch" \
      org.opencontainers.image.description="Real-time flight-flutter-test monitoring service" \
      org.opencontainers.image.licenses="Apache-2.0"

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    OPENBLAS_NUM_THREADS=1

# Unprivileged user with a fixed uid/gid (10001), so host-side volume permissions are
# predictable; its home holds rerun's config (analytics switched off below).
RUN groupadd --system --gid 10001 flutterwatch \
 && useradd --system --uid 10001 --gid flutterwatch --create-home \
        --home-dir /home/flutterwatch --shell /usr/sbin/nologin flutterwatch

# Exact dependency set (no resolver at build time), checked for consistency.
COPY docker/requirements.lock /tmp/requirements.lock
RUN pip install --no-deps -r /tmp/requirements.lock
COPY --from=build /wheels/ /tmp/wheels/
RUN pip install --no-deps /tmp/wheels/flutterwatch-*.whl \
 && pip check \
 && rm -rf /tmp/wheels /tmp/requirements.lock

# Read-only inputs of the compose demo: the BAH wing model, the test-point schedule, the
# health check. Everything written goes to /data.
WORKDIR /app
COPY models/bah_wing.json /app/models/bah_wing.json
COPY docker/schedule.json /app/docker/schedule.json
COPY docker/healthcheck.py /app/docker/healthcheck.py

# Sessions (loci.json; sessions/<UTC start>-<run id>/ with session.mcap, session.rrd, report.json,
# one folder per monitor run: monitor --session-dir). Created and owned by the
# service user before VOLUME, so a fresh named volume inherits that ownership.
RUN mkdir -p /data && chown flutterwatch:flutterwatch /data

USER flutterwatch
# rerun asks about analytics on first use and would write a config anyway: say no, once.
RUN rerun analytics disable >/dev/null

VOLUME ["/data"]
WORKDIR /data

# No HEALTHCHECK in the image: it serves one-shot roles too (predict, replay, recover), for
# which "healthy" means nothing. compose.yaml gives the monitor one (docker/healthcheck.py:
# its status queryable answers through the router).
HEALTHCHECK NONE

ENTRYPOINT ["flutterwatch"]
CMD ["--help"]
