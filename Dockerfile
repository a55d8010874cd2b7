# The SkyRelay image: the skyrelay command (sim, gcs, replay, report, plan, sil) and the
# missions, run as a non-root user. docker-compose.yml starts the fleet, the ground
# station and (profile "replay") a replay from it; see the README, "Containers".
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

RUN useradd --create-home --uid 10001 --user-group --shell /usr/sbin/nologin skyrelay

WORKDIR /opt/skyrelay

# Dependencies first, from the project file alone, so that a source change rebuilds only
# the last layers. The stub packages let pip resolve and build the project's metadata.
COPY pyproject.toml README.md ./
RUN mkdir -p planner vehicle_sim ground_station netem skyrelay \
    && touch planner/__init__.py vehicle_sim/__init__.py ground_station/__init__.py \
             netem/__init__.py skyrelay/__init__.py \
    && pip install . \
    && pip uninstall --yes skyrelay \
    && rm -rf planner vehicle_sim ground_station netem skyrelay build ./*.egg-info

# The package itself (not editable), the missions and the deploy helpers.
COPY planner ./planner
COPY vehicle_sim ./vehicle_sim
COPY ground_station ./ground_station
COPY netem ./netem
COPY skyrelay ./skyrelay
RUN pip install --no-deps . && rm -rf build ./*.egg-info
COPY missions ./missions
COPY deploy ./deploy

# /out is the ground station's output volume; numba and matplotlib need writable caches.
RUN install -d -o skyrelay -g skyrelay /out /home/skyrelay/.cache/numba
ENV NUMBA_CACHE_DIR=/home/skyrelay/.cache/numba \
    MPLCONFIGDIR=/home/skyrelay/.cache/matplotlib \
    MPLBACKEND=Agg

USER skyrelay

# What is checked comes from SKYRELAY_HEALTHCHECK (docker-compose.yml sets it per
# service: fleet:PORT, udp:PORT); unset, it checks that the package imports.
HEALTHCHECK --interval=10s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "/opt/skyrelay/deploy/healthcheck.py"]

CMD ["skyrelay", "--help"]
