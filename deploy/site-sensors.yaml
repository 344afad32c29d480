# The site's one sensors file, read by every instance (docker-compose.yml mounts it in
# both); each serves the sensors its --shard is assigned (GET /v1/sensors says which).
sensors:
  - {name: north, url: "udp://0.0.0.0:2368", type: hdl-32e, pose: "0,0,3.27,0,8,0"}
  - {name: south, url: "udp://0.0.0.0:2369", type: vlp-16}
  - {name: east, url: "udp://0.0.0.0:2370", type: vlp-32c}
  - {name: west, url: "udp://0.0.0.0:2371", type: hdl-32e, cover: surround}
