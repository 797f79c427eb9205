# syntax=docker/dockerfile:1
# Speech-Gesture GAN inference service: onnxruntime only (no torch), non-root, the committed model store.
# Build: docker build -t speech-gesture-gan .    Run: docker run -p 8000:8000 speech-gesture-gan

# ---- build: install the serving dependencies and the app into a virtual environment ----
FROM python:3.11-slim-bookworm AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
RUN python -m venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH
RUN pip install --upgrade "pip>=25.3" "setuptools>=80"
WORKDIR /src
COPY pyproject.toml README.md ./
COPY app ./app
# Only app/ is copied, so the wheel holds the service alone (exporter/ is a training tool of the checkout), and
# `pip install .` takes only [project].dependencies: the train extra (torch) is never installed here.
RUN pip install . && pip uninstall --yes pip setuptools wheel

# ---- runtime: the venv, the model store, a non-root user ----
FROM python:3.11-slim-bookworm AS runtime
# The base image's own pip and setuptools stay in /usr/local: upgraded past their known vulnerabilities too.
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
RUN python -m pip install --upgrade "pip>=25.3" "setuptools>=80"
RUN groupadd --system --gid 10001 gesture \
    && useradd --system --uid 10001 --gid 10001 --no-create-home --shell /usr/sbin/nologin gesture \
    && mkdir -p /var/lib/gesture && chown gesture /var/lib/gesture
COPY --from=build /opt/venv /opt/venv
COPY --chown=root:root model_store /srv/model_store
COPY --chown=root:root examples/speech.wav examples/words.json examples/words.TextGrid /srv/examples/
WORKDIR /srv
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    OPENBLAS_NUM_THREADS=1 \
    GESTURE_MODEL_STORE=/srv/model_store \
    GESTURE_EXAMPLES_DIR=/srv/examples \
    GESTURE_DATA_DIR=/var/lib/gesture \
    GESTURE_HOST=0.0.0.0 \
    GESTURE_PORT=8000
USER 10001:10001
EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/health/ready' % os.environ.get('GESTURE_PORT', '8000'), timeout=3)"]
# SIGTERM → uvicorn stops accepting and lets in-flight requests finish (GESTURE_SHUTDOWN_GRACE_SECONDS).
STOPSIGNAL SIGTERM
CMD ["python", "-m", "app"]
