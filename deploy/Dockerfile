# The eha-health image: the release `eha` binary and the C runtime it links (glibc, libm, libgcc_s and the loader),
# on the empty base image. Nothing is pulled from a registry: deploy/build-image.sh builds the binary on this host
# and prepares the build context (deploy/.context/) this file is copied into.
FROM scratch
COPY rootfs/ /
# The default estimator is in the binary (models/estimator.bin, embedded at build time and checked against this
# build by build-image.sh): the prognostics node starts without training. Only a non-default estimator
# (EHA_ESTIMATOR_ARGS in docker-compose.yml) is trained at start, logging its progress, and cached here.
ENV EHA_CACHE_DIR=/cache
ENV RUST_LOG=info
WORKDIR /data
ENTRYPOINT ["/usr/local/bin/eha"]
CMD ["--help"]
