# complex-yolo CPU image: multi-stage, ONNX Runtime from its PyPI wheel, non-root, health check.
# Build:  docker build -t complex-yolo .
# CUDA:   docker build -f Dockerfile --build-arg FLAVOUR=gpu --build-arg FEATURES=cuda \
#           --build-arg RUNTIME_IMAGE=nvidia/cuda:13.0.0-cudnn-runtime-ubuntu24.04 -t complex-yolo:cuda .
ARG RUNTIME_IMAGE=debian:bookworm-slim

FROM rust:1.95-slim-bookworm AS build
ARG FEATURES=""
RUN apt-get update && apt-get install -y --no-install-recommends python3 python3-pip && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
ARG FLAVOUR=cpu
RUN scripts/setup-ort.sh ${FLAVOUR}
RUN cargo build --release --locked ${FEATURES:+--features ${FEATURES}} \
 && mkdir -p /out/bin /out/lib \
 && cp target/release/cyolo /out/bin/ \
 && cp -a third_party/onnxruntime*/libonnxruntime* /out/lib/

FROM ${RUNTIME_IMAGE}
RUN apt-get update && apt-get install -y --no-install-recommends ca-certificates curl \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --home /opt/cyolo cyolo
COPY --from=build /out/bin/cyolo /opt/cyolo/bin/cyolo
COPY --from=build /out/lib/ /opt/cyolo/lib/
COPY models/ /opt/cyolo/models/
USER cyolo
WORKDIR /opt/cyolo
ENV CYOLO_MODEL=/opt/cyolo/models/complex-yolo-v1.onnx \
    CYOLO_HTTP_ADDR=0.0.0.0:8080 \
    CYOLO_GRPC_ADDR=0.0.0.0:50051 \
    CYOLO_ORT_LIB=/opt/cyolo/lib/libonnxruntime.so \
    CYOLO_LOG_FORMAT=json
EXPOSE 8080 50051
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s \
  CMD curl -fsS http://127.0.0.1:8080/healthz || exit 1
ENTRYPOINT ["/opt/cyolo/bin/cyolo"]
CMD ["serve"]
