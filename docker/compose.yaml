# FlutterWatch ground station on one host: a zenoh router, the predicted loci (one-shot), the
# monitor and a simulated flight test, all connecting to the router in client mode.
#
#   docker compose -f docker/compose.yaml up --build          # run; Ctrl-C stops
#   docker compose -f docker/compose.yaml --profile viewer up  # plus a rerun web viewer
#
# Sessions land in the named volume `sessions` (/data in the containers): loci.json, and one
# folder per monitor run, /data/sessions/<UTC start>-<run id>/ with session.mcap, session.rrd
# and report.json: a crash-restart or the next `compose up` starts a new folder and never
# overwrites a recorded flight (the monitor refuses an existing file; only the loci, recomputed
# from the model, are replaced: predict --overwrite). Multi-machine set-up (router, sources and monitors on different
# hosts) and TLS/access control: docs/deploy.md and zenoh/router-secure.json5.
#
# tests/deploy/test_docker_files.py parses this file: every flutterwatch command line must
# parse with the real CLI, every endpoint must be a listen endpoint of the router's mounted
# configuration, and volumes/depends_on must be consistent.

name: flutterwatch

x-flutterwatch:
  # the monitor's rerun sink: a .rrd file by default; with the viewer profile, stream to it:
  #   FLUTTERWATCH_RERUN=--viewer=rerun+http://viewer:9876/proxy docker compose --profile viewer up
  viewer_sink: "--viewer=rerun+http://viewer:9876/proxy"
  rrd_sink: "--rrd=session.rrd"

x-service: &service
  image: flutterwatch:0.2.0
  environment:
    # one JSON object per log line (docs/deploy.md): what a container log collector parses
    FLUTTERWATCH_LOG_FORMAT: json
  build:
    context: ..
    dockerfile: docker/Dockerfile
  volumes:
    - sessions:/data
  networks:
    - telemetry
  security_opt:
    - no-new-privileges:true
  cap_drop:
    - ALL

services:
  router:
    # zenohd of the same release line as the eclipse-zenoh 1.10 Python wheel
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ./zenoh/router.json5:/etc/zenoh/router.json5:ro
    ports:
      # plain TCP without access control: published on this host's loopback only. For sources
      # and monitors on other machines, mount zenoh/router-secure.json5 (TLS, mutual
      # authentication, per-aircraft ACL; docs/deploy.md) and publish "7447:7447/tcp"
      - "127.0.0.1:7447:7447/tcp"
    networks:
      - telemetry
    environment:
      RUST_LOG: info
    restart: unless-stopped

  predict:
    <<: *service
    # loci of the BAH wing, written once before the monitor starts
    command: ["predict", "/app/models/bah_wing.json", "--speeds", "100:1400:10",
              "--out", "/data/loci.json", "--overwrite"]
    restart: "no"

  monitor:
    <<: *service
    command: ["monitor", "--loci", "/data/loci.json", "--aircraft", "bah",
              "--mode", "client", "--connect", "tcp/router:7447",
              "--session-dir", "/data/sessions",
              "--mcap", "session.mcap", "--report", "report.json",
              "${FLUTTERWATCH_RERUN:---rrd=session.rrd}"]
    depends_on:
      predict:
        condition: service_completed_successfully
      router:
        condition: service_started
    healthcheck:
      test: ["CMD", "python", "/app/docker/healthcheck.py", "--connect", "tcp/router:7447",
             "--key", "flutterwatch/bah/status"]
      interval: 10s
      timeout: 8s
      start_period: 20s
      retries: 3
    # SIGTERM first: the monitor closes its MCAP file (finished, indexed); at worst a kill
    # loses the last second, and `flutterwatch recover` restores the rest
    stop_grace_period: 20s
    # a client fails at start while the router is not yet listening: try again
    restart: on-failure

  source:
    <<: *service
    # the simulated aircraft; on a real test this is the telemetry receiver's publisher
    command: ["simulate", "/app/models/bah_wing.json",
              "--schedule", "/app/docker/schedule.json",
              "--rate", "512",
              "--sensors", "s1_h1,s1_h3,s2_h1,s2_h3,s3_h1,s3_h3,s4_h1,s4_h3,s5_h1,s5_h3",
              "--speedup", "4",
              "--aircraft", "bah",
              "--mode", "client", "--connect", "tcp/router:7447"]
    depends_on:
      router:
        condition: service_started
      monitor:
        condition: service_healthy
    restart: on-failure

  viewer:
    <<: *service
    profiles: ["viewer"]
    # rerun's web viewer and gRPC proxy (the binary shipped in the rerun-sdk wheel); open
    # http://localhost:9090 and the monitor streams to rerun+http://viewer:9876/proxy
    entrypoint: ["rerun"]
    command: ["--serve-web", "--bind", "0.0.0.0", "--port", "9876",
              "--web-viewer-port", "9090", "--server-memory-limit", "2GB"]
    ports:
      - "127.0.0.1:9090:9090/tcp"
      - "127.0.0.1:9876:9876/tcp"
    restart: unless-stopped

  # --- Dask profile (issue 18): a scheduler and workers for `flutterwatch campaign` and
  # `flutterwatch predict --monte-carlo`, on the service image (dask's own CLI as entrypoint).
  #   docker compose -f docker/compose.yaml --profile dask up -d dask-scheduler dask-worker
  #   docker compose -f docker/compose.yaml --profile dask run --rm predict campaign \
  #       /data/flight1.mcap /data/flight2.mcap --out /data/campaign --scheduler tcp://dask-scheduler:8786
  # (docs/deploy.md, "Campaign and Monte-Carlo on Dask"; tests/campaign/test_deploy_dask.py)
  dask-scheduler:
    <<: *service
    profiles: ["dask"]
    entrypoint: ["dask"]
    command: ["scheduler", "--host", "0.0.0.0", "--port", "8786", "--no-dashboard"]
    ports:
      # for clients on this host only; containers reach it as tcp://dask-scheduler:8786
      - "127.0.0.1:8786:8786/tcp"
    restart: unless-stopped

  dask-worker:
    <<: *service
    profiles: ["dask"]
    entrypoint: ["dask"]
    # one thread per worker process (the identification and the eigen-solutions are
    # single-threaded BLAS work); scale with `--scale dask-worker=N` or --nworkers
    command: ["worker", "tcp://dask-scheduler:8786", "--nworkers", "2", "--nthreads", "1",
              "--local-directory", "/tmp/dask", "--no-dashboard"]
    depends_on:
      dask-scheduler:
        condition: service_started
    restart: unless-stopped
  # --- end Dask profile ---

networks:
  telemetry: {}

volumes:
  sessions: {}
