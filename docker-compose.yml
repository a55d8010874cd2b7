# SkyRelay's SIL stack: an MQTT broker, the simulated fleet and the ground station, flying
# one mission to its end.
#
#   docker compose up --build --exit-code-from gcs
#
# runs the demo mission and exits with the ground station's code (0 the chain reaches
# the destination, 1 the mission failed, 2 bad input, 3 a runtime fault), stopping the
# other containers. The report, pictures and mission.tlog are in the volume
# "skyrelay-out" (docker compose cp gcs:/out ./out copies them out). Replay it to MQTT:
#
#   docker compose --profile replay run --rm replay
#
# Every setting is an environment variable with a default (README, "Containers"); put
# yours in a .env file beside this one. tests/integration/test_compose_native.py runs
# these very services natively (no container engine) in CI.

name: skyrelay

x-skyrelay: &skyrelay
  build: .
  image: skyrelay:${SKYRELAY_IMAGE_TAG:-local}
  init: true
  environment: &skyrelay-env
    SKYRELAY_DATA: /data/dem
  volumes: &skyrelay-volumes
    - skyrelay-out:/out
    # DEM files named by a bare file name in a mission (the paper's scenarios need
    # ChrismasTerrain.tif: SKYRELAY_DEM_DIR=../shared/data/dem)
    - ${SKYRELAY_DEM_DIR:-./missions}:/data/dem:ro

services:
  mosquitto:
    image: eclipse-mosquitto:2
    user: "1883:1883"  # the image's mosquitto user: the broker never runs as root
    command: ["sh", "/skyrelay/mosquitto/entrypoint.sh"]
    environment:
      SKYRELAY_MQTT_PORT: ${SKYRELAY_MQTT_PORT:-1883}
      SKYRELAY_MQTT_GCS_PASSWORD: ${SKYRELAY_MQTT_GCS_PASSWORD:-gcs-demo}
      SKYRELAY_MQTT_VIEWER_PASSWORD: ${SKYRELAY_MQTT_VIEWER_PASSWORD:-viewer-demo}
      SKYRELAY_MQTT_REPLAY_PASSWORD: ${SKYRELAY_MQTT_REPLAY_PASSWORD:-replay-demo}
      SKYRELAY_MQTT_RUN_DIR: /mosquitto/data
    volumes:
      - ./deploy/mosquitto:/skyrelay/mosquitto:ro
    ports:
      # viewers on this machine: mqtt://viewer:PASSWORD@127.0.0.1:1883
      - "127.0.0.1:${SKYRELAY_MQTT_HOST_PORT:-1883}:${SKYRELAY_MQTT_PORT:-1883}"
    healthcheck:
      test: ["CMD", "mosquitto_sub", "-h", "127.0.0.1", "-p", "${SKYRELAY_MQTT_PORT:-1883}",
             "-u", "viewer", "-P", "${SKYRELAY_MQTT_VIEWER_PASSWORD:-viewer-demo}",
             "-t", "$$SYS/broker/version", "-C", "1", "-W", "3"]
      interval: 5s
      timeout: 5s
      retries: 5
      start_period: 10s

  gcs:
    <<: *skyrelay
    command: ["skyrelay", "gcs", "${SKYRELAY_MISSION:-missions/demo.toml}",
              "--vehicle", "udpin://0.0.0.0:${SKYRELAY_MAVLINK_PORT:-14550}",
              "--mqtt", "mqtt://gcs@mosquitto:${SKYRELAY_MQTT_PORT:-1883}",
              "--lockstep", "vehicles:${SKYRELAY_CLOCK_PORT:-14700}",
              "--discovery-timeout", "${SKYRELAY_DISCOVERY_TIMEOUT:-60}",
              "--out", "/out", "--no-progress", "--log-level", "${SKYRELAY_LOG_LEVEL:-warning}"]
    environment:
      <<: *skyrelay-env
      SKYRELAY_HEALTHCHECK: udp:${SKYRELAY_MAVLINK_PORT:-14550}
      # the password in the environment, not on the command line (ps shows that to all)
      SKYRELAY_MQTT_PASSWORD: ${SKYRELAY_MQTT_GCS_PASSWORD:-gcs-demo}
    depends_on:
      mosquitto:
        condition: service_healthy

  vehicles:
    <<: *skyrelay
    # vehicle i (system id i) sends to gcs:PORT, all on one port, and replies to whoever
    # talks to it, like PX4 SITL instances behind a MAVProxy multiplexer. The fleet hosts
    # the lockstep clock the ground station joins: one virtual clock across containers,
    # so that a run is the same however the host schedules them
    command: ["skyrelay", "sim", "--count", "${SKYRELAY_FLEET_SIZE:-6}",
              "--mission", "${SKYRELAY_MISSION:-missions/demo.toml}",
              "--flavor", "${SKYRELAY_FLAVOR:-px4}", "--speedup", "${SKYRELAY_SPEEDUP:-max}",
              "--lockstep-port", "${SKYRELAY_CLOCK_PORT:-14700}", "--lockstep-bind", "0.0.0.0",
              "--host", "gcs", "--base-port", "${SKYRELAY_MAVLINK_PORT:-14550}", "--shared-port",
              "--bind", "0.0.0.0", "--control-port", "${SKYRELAY_CONTROL_PORT:-14600}",
              "--no-status", "--log-level", "${SKYRELAY_LOG_LEVEL:-warning}"]
    environment:
      <<: *skyrelay-env
      SKYRELAY_HEALTHCHECK: fleet:${SKYRELAY_CONTROL_PORT:-14600}
    depends_on:
      gcs:
        condition: service_started

  replay:
    <<: *skyrelay
    profiles: ["replay"]
    command: ["skyrelay", "replay", "/out/mission.tlog",
              "--mission", "${SKYRELAY_MISSION:-missions/demo.toml}",
              "--mqtt", "mqtt://replay@mosquitto:${SKYRELAY_MQTT_PORT:-1883}",
              "--speed", "${SKYRELAY_REPLAY_SPEED:-1}"]
    environment:
      <<: *skyrelay-env
      SKYRELAY_MQTT_PASSWORD: ${SKYRELAY_MQTT_REPLAY_PASSWORD:-replay-demo}
    depends_on:
      mosquitto:
        condition: service_healthy

volumes:
  skyrelay-out:
