# gearmon as containers: the official Zenoh router image plus one gearmon image for every node.
#
#   python deploy/make_certs.py deploy/certs router sim monitor record alarms view replay
#   docker compose up --build                 # router, two simulated gearboxes, monitor, alarms, recorder
#   docker compose -f compose.yaml -f deploy/compose.scale-out.yaml up   # a group of three monitors shares them
#
# The router's port 7447 is published on 127.0.0.1 only; GEARMON_ROUTER_PUBLISH=0.0.0.0:7447 (or
# an address of this host) lets other hosts connect. Every file mounted from the host must exist
# (`create_host_path: false`): a missing certificate stops `docker compose up` with an error
# instead of becoming an empty directory in the container.
#
# All links are mutual TLS with per-node certificates (common name = node name, which the router's
# access control in deploy/router.json5 uses to grant each role only the keys it publishes).
# Only the router publishes a port. Multi-host: run the router (or a chain of them, see
# deploy/edge-router.json5 and docs/streaming.md) where the nodes of each site can reach it, and
# point each node's deploy/client.json5 at its site's router.

x-ca: &ca {type: bind, source: ./deploy/certs/ca.pem, target: /certs/ca.pem, read_only: true, bind: {create_host_path: false}}
x-client: &client {type: bind, source: ./deploy/client.json5, target: /deploy/client.json5, read_only: true, bind: {create_host_path: false}}

x-gearmon: &gearmon
  build:
    context: .
    dockerfile: deploy/Dockerfile
  image: gearmon:latest
  restart: unless-stopped
  depends_on: [router]
  networks: [gearmon]

services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/deploy/router.json5"]    # the image's entrypoint is zenohd
    init: true
    restart: unless-stopped
    ports:
      - "${GEARMON_ROUTER_PUBLISH:-127.0.0.1:7447}:7447"   # tls/[::]:7447 inside; mTLS refuses clients without a gearmon certificate
    volumes:
      - {type: bind, source: ./deploy/router.json5, target: /deploy/router.json5, read_only: true, bind: {create_host_path: false}}
      - *ca
      - {type: bind, source: ./deploy/certs/router.pem, target: /certs/router.pem, read_only: true, bind: {create_host_path: false}}
      - {type: bind, source: ./deploy/certs/router.key, target: /certs/router.key, read_only: true, bind: {create_host_path: false}}
    networks:
      gearmon:
        aliases: [central]

  sim-gb-a1:
    <<: *gearmon
    command: ["sim", "--gearbox", "gb-a1", "--crack", "0.10", "--onset", "60", "--zenoh-config", "/deploy/client.json5"]
    volumes: &sim-volumes
      - *client
      - *ca
      - {type: bind, source: ./deploy/certs/sim.pem, target: /certs/node.pem, read_only: true, bind: {create_host_path: false}}
      - {type: bind, source: ./deploy/certs/sim.key, target: /certs/node.key, read_only: true, bind: {create_host_path: false}}

  sim-gb-b1:
    <<: *gearmon
    command: ["sim", "--gearbox", "gb-b1", "--seed", "1", "--zenoh-config", "/deploy/client.json5"]
    volumes: *sim-volumes

  monitor:
    <<: *gearmon
    # This one monitor takes every gearbox; deploy/compose.scale-out.yaml makes it one member of a
    # monitor group of three that share the gearboxes by themselves (each monitored exactly once).
    command: ["monitor", "--gearbox", "*", "--state-dir", "/data/state",
              "--zenoh-config", "/deploy/client.json5"]
    volumes:
      - monitor-state:/data/state          # learned baselines and chart state survive restarts
      - *client
      - *ca
      - {type: bind, source: ./deploy/certs/monitor.pem, target: /certs/node.pem, read_only: true, bind: {create_host_path: false}}
      - {type: bind, source: ./deploy/certs/monitor.key, target: /certs/node.key, read_only: true, bind: {create_host_path: false}}

  alarms:
    <<: *gearmon
    command: ["alarms", "--gearbox", "*", "--zenoh-config", "/deploy/client.json5"]
    volumes:
      - *client
      - *ca
      - {type: bind, source: ./deploy/certs/alarms.pem, target: /certs/node.pem, read_only: true, bind: {create_host_path: false}}
      - {type: bind, source: ./deploy/certs/alarms.key, target: /certs/node.key, read_only: true, bind: {create_host_path: false}}

  record:
    <<: *gearmon
    command: ["record", "--out", "/data/recordings/gearmon.mcap", "--rotate-time", "3600",
              "--zenoh-config", "/deploy/client.json5"]
    volumes:
      - recordings:/data/recordings
      - *client
      - *ca
      - {type: bind, source: ./deploy/certs/record.pem, target: /certs/node.pem, read_only: true, bind: {create_host_path: false}}
      - {type: bind, source: ./deploy/certs/record.key, target: /certs/node.key, read_only: true, bind: {create_host_path: false}}

volumes:
  monitor-state:
  recordings:

networks:
  gearmon:
