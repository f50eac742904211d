# The pofd runtime image: slim Debian 12, MuJoCo 2.2.2's library from PyPI's wheel (built
# with AVX, self-contained: it needs only libc), the one `pofd` binary, a non-root user.
# Build from the repository root:
#
#   docker build -f deploy/Dockerfile -t pofd .
#       builds the binary from source in a public Rust image, on the wheel's library and
#       headers (pip download, SHA-256 pinned in scripts/mujoco.sh) (users);
#   docker build -f deploy/Dockerfile --build-arg BINARY=host \
#       --build-arg BASE=IMAGE --build-arg BUILDER=IMAGE -t pofd CONTEXT
#       copies CONTEXT/target/release/pofd and CONTEXT/mujoco/lib/libmujoco.so.2.2.2 instead
#       (CI: no image registry is reachable, so BASE and BUILDER are a locally imported
#       Debian 12; see deploy/test-compose.sh). Both MuJoCo builds have the same soname and
#       headers, so a binary built on Debian's runs on the wheel's library too.
ARG BASE=debian:bookworm-slim
ARG BUILDER=rust:1-bookworm

FROM ${BUILDER} AS binary
ARG BINARY=build
WORKDIR /src
COPY . .
RUN if [ "$BINARY" = host ]; then \
        cp target/release/pofd /pofd && cp mujoco/lib/libmujoco.so.2.2.2 /libmujoco.so.2.2.2; \
    else \
        apt-get update && apt-get install -y --no-install-recommends libclang-dev python3-pip \
        && bash -c 'source scripts/mujoco.sh && mujoco_fetch_wheel /opt/mujoco' \
        && MUJOCO_DIR=/opt/mujoco cargo build --release --locked -p pofd \
        && cp target/release/pofd /pofd && cp /opt/mujoco/lib/libmujoco.so.2.2.2 /; \
    fi

FROM ${BASE}
COPY --from=binary /libmujoco.so.2.2.2 /usr/local/lib/
RUN ldconfig \
    && useradd --uid 10001 --create-home pofd \
    && mkdir -p /data /tmp/iceoryx2 /home/pofd/run /secrets /ca \
    && chown pofd:pofd /data /tmp/iceoryx2 /home/pofd/run /secrets /ca
COPY --from=binary /pofd /usr/local/bin/pofd
# One UID in every container: iceoryx2's shared memory and files are per user.
USER 10001
ENTRYPOINT ["pofd"]
CMD ["--help"]
