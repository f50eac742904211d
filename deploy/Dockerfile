# The pofd runtime image: slim Debian 12, Debian's MuJoCo 2.2.2, the one `pofd` binary, a
# non-root user. Build from the repository root:
#
#   docker build -f deploy/Dockerfile -t pofd .
#       builds the binary from source in a public Rust image (users);
#   docker build -f deploy/Dockerfile --build-arg BINARY=host \
#       --build-arg BASE=IMAGE --build-arg BUILDER=IMAGE -t pofd CONTEXT
#       copies CONTEXT/target/release/pofd instead (CI: no image registry is reachable, so
#       BASE and BUILDER are a locally imported Debian 12; see deploy/test-compose.sh).
ARG BASE=debian:bookworm-slim
ARG BUILDER=rust:1-bookworm

FROM ${BUILDER} AS binary
ARG BINARY=build
WORKDIR /src
COPY . .
RUN if [ "$BINARY" = host ]; then \
        cp target/release/pofd /pofd; \
    else \
        apt-get update && apt-get install -y --no-install-recommends libmujoco-dev libclang-dev \
        && cargo build --release --locked -p pofd && cp target/release/pofd /pofd; \
    fi

FROM ${BASE}
RUN apt-get update \
    && apt-get install -y --no-install-recommends libmujoco2.2.2 \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --uid 10001 --create-home pofd \
    && mkdir -p /data /tmp/iceoryx2 /home/pofd/run /secrets /ca \
    && chown pofd:pofd /data /tmp/iceoryx2 /home/pofd/run /secrets /ca
COPY --from=binary /pofd /usr/local/bin/pofd
# One UID in every container: iceoryx2's shared memory and files are per user.
USER 10001
ENTRYPOINT ["pofd"]
CMD ["--help"]
