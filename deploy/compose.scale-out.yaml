# Two monitors that split the gearboxes by key pattern, over compose.yaml:
#
#   docker compose -f compose.yaml -f deploy/compose.scale-out.yaml up
#
# The first monitor takes gb-a*, the second gb-b*: together every gearbox of compose.yaml, each
# exactly once (tests/test_compose.py checks it). Paths are relative to compose.yaml's folder.

x-ca: &ca {type: bind, source: ./deploy/certs/ca.pem, target: /certs/ca.pem, read_only: true, bind: {create_host_path: false}}
x-client: &client {type: bind, source: ./deploy/client.json5, target: /deploy/client.json5, read_only: true, bind: {create_host_path: false}}

services:
  monitor:
    command: ["monitor", "--gearbox", "gb-a*", "--state-dir", "/data/state", "--zenoh-config", "/deploy/client.json5"]

  monitor-b:
    image: gearmon:latest
    restart: unless-stopped
    depends_on: [router]
    networks: [gearmon]
    command: ["monitor", "--gearbox", "gb-b*", "--state-dir", "/data/state", "--zenoh-config", "/deploy/client.json5"]
    volumes:
      - monitor-b-state:/data/state
      - *client
      - *ca
      - {type: bind, source: ./deploy/certs/monitor.pem, target: /certs/node.pem, read_only: true, bind: {create_host_path: false}}
      - {type: bind, source: ./deploy/certs/monitor.key, target: /certs/node.key, read_only: true, bind: {create_host_path: false}}

volumes:
  monitor-b-state:
