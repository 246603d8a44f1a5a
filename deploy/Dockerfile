# The wdrq release binaries in a small image, for the Kubernetes manifests in deploy/k8s/.
#   docker build -f deploy/Dockerfile -t wdrq .
FROM rust:1.88-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked -p trainer --bin wdrq \
 && strip target/release/wdrq

FROM debian:bookworm-slim
RUN useradd --uid 10001 --create-home wdrq
COPY --from=build /src/target/release/wdrq /usr/local/bin/wdrq
USER wdrq
WORKDIR /study
ENTRYPOINT ["wdrq"]
