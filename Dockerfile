# dess: one image for every process of a distributed run (router, plant, agents, recorder).
# The container's command is a `dess` subcommand; see docker-compose.yml.
# The base image is pinned by version and digest (python 3.11.14, Debian bookworm, slim).
ARG PYTHON_IMAGE=python:3.11.14-slim-bookworm@sha256:65a93d69fa75478d554f4ad27c85c1e69fa184956261b4301ebaf6dbb0a3543d

# build the wheel: the image installs what a user's `pip install dess-*.whl` installs, nothing more
FROM ${PYTHON_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY . /src
RUN pip wheel --no-deps -w /wheels /src

FROM ${PYTHON_IMAGE}
ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
COPY --from=build /wheels /wheels
# EXTRAS: optional extras of the wheel, e.g. "[cluster]" (dask distributed: compose profile cluster)
ARG EXTRAS=""
RUN pip install "$(ls /wheels/dess-*.whl)${EXTRAS}" && rm -rf /wheels
WORKDIR /app
RUN mkdir -p /app/logs

# Zenoh hub port (only the router service listens)
EXPOSE 7447
ENTRYPOINT ["dess"]
CMD ["--help"]
