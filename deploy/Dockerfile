# The eha-health image: the release `eha` binary and the C runtime it links (glibc, libm, libgcc_s and the loader),
# on the empty base image. Nothing is pulled from a registry: deploy/build-image.sh builds the binary on this host
# and prepares the build context (deploy/.context/) this file is copied into.
FROM scratch
COPY rootfs/ /
# The estimator and the failure maps are cached here (a volume in docker-compose.yml: trained once, ~2.5 min).
ENV EHA_CACHE_DIR=/cache
ENV RUST_LOG=info
WORKDIR /data
ENTRYPOINT ["/usr/local/bin/eha"]
CMD ["--help"]
