# The vabs image the manifests run (image: vabs:0.1.0): Debian packages only, the binary from
# a tree built on the same Debian release (deploy/build.sh). From the repository root:
#   deploy/build.sh && docker build -f deploy/k8s/Dockerfile -t vabs:0.1.0 .
FROM debian:bookworm-slim
COPY deploy/install_deps.sh /usr/local/share/vabs/install_deps.sh
RUN /usr/local/share/vabs/install_deps.sh run && rm -rf /var/lib/apt/lists/*
COPY build/vabs /usr/local/bin/vabs
# The coordinator without libtorch and OpenCV (cli/coordinator_main.cc), for a lighter pod.
COPY build/vabs-coordinator /usr/local/bin/vabs-coordinator
COPY studies /usr/local/share/vabs/studies
USER 10001:10001
ENTRYPOINT ["/usr/local/bin/vabs"]
