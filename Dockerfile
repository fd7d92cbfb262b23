# vgr on Debian 12 with the PoCL CPU device, in four stages (docs/container.md):
#   build   - the whole toolchain (scripts/install-deps.sh), vgr built and installed under /stage
#   runtime - the base image plus the run-time packages only, and the installed vgr from the build stage
#   test    - the runtime image running `vgr devices` and a tiny synth / prep / fit on PoCL
#   final   - the runtime image plus the test's report: the image is only produced if the test passed
# Built with scripts/container.sh, from a base image made with debootstrap (no registry pull):
#   podman build --isolation chroot --pull=never --build-arg BASE_IMAGE=... -t localhost/vgr .
# BASE_IMAGE can be any Debian 12 image (debian:12 where a registry is at hand).
ARG BASE_IMAGE=localhost/vgr-debian12-base

# --- build -----------------------------------------------------------------------------------------------
FROM ${BASE_IMAGE} AS build
# Parallel compiles; 1 by default, for a shared 2-core machine (scripts/container.sh passes JOBS).
ARG JOBS=1
ARG DEBIAN_FRONTEND=noninteractive
ENV CCACHE_DISABLE=1
WORKDIR /src/vgr
# The dependencies first, so that a change of the sources does not install them again.
COPY scripts/install-deps.sh scripts/
RUN scripts/install-deps.sh && rm -rf /var/lib/apt/lists/*
COPY . .
RUN BUILD_TYPE=Release CMAKE_ARGS=-DVGR_BUILD_TESTS=OFF JOBS="${JOBS}" scripts/build.sh \
    && DESTDIR=/stage cmake --install build --prefix /usr/local \
    && strip /stage/usr/local/bin/vgr \
    && echo "vgr needs:" && readelf -d /stage/usr/local/bin/vgr | grep NEEDED

# --- runtime ---------------------------------------------------------------------------------------------
FROM ${BASE_IMAGE} AS runtime
ARG DEBIAN_FRONTEND=noninteractive
# No manuals, info pages, translations or documentation in this image (the licences stay).
RUN printf '%s\n' 'path-exclude=/usr/share/doc/*' 'path-include=/usr/share/doc/*/copyright' \
        'path-exclude=/usr/share/man/*' 'path-exclude=/usr/share/info/*' 'path-exclude=/usr/share/locale/*' \
        'path-include=/usr/share/locale/locale.alias' > /etc/dpkg/dpkg.cfg.d/vgr-runtime-excludes
# The OpenCL ICD loader, PoCL's CPU device, and the packages of the libraries `readelf -d` lists for vgr
# (OpenCV 4.6's optflow lives in libopencv-contrib406); their own dependencies come with them.
# RUNTIME_EXTRA: more Debian packages, e.g. "mesa-opencl-icd clinfo" (rusticl; RUSTICL_ENABLE=llvmpipe).
ARG RUNTIME_EXTRA=""
RUN apt-get update -qq \
    && apt-get install -y -qq --no-install-recommends \
         ocl-icd-libopencl1 pocl-opencl-icd \
         libclblast1 libopenimageio2.4 zlib1g \
         libopencv-core406 libopencv-imgproc406 libopencv-video406 libopencv-videoio406 libopencv-contrib406 \
         ${RUNTIME_EXTRA} > /dev/null \
    && apt-get clean && rm -rf /var/lib/apt/lists/* /var/cache/debconf/*-old /var/log/apt /var/log/dpkg.log
COPY --from=build /stage/usr/local/ /usr/local/
# Kernels are compiled by the driver on first use and cached here (mount a volume to keep them).
ENV VGR_CACHE_DIR=/var/cache/vgr
RUN mkdir -m 1777 /var/cache/vgr /work
WORKDIR /work
ENTRYPOINT ["vgr"]
CMD ["devices"]

# --- test ------------------------------------------------------------------------------------------------
FROM runtime AS test
# The linker finds every library, PoCL is listed, and a tiny clip goes through synth, prep and a 20-step
# fit on it, leaving a scene, a model, a checkpoint and a finite PSNR. The report is printed either way.
RUN set -eu; mkdir -p /check; cd /check; \
    trap 'tr "\r" "\n" < /check/report.txt' EXIT; \
    ldd /usr/local/bin/vgr > report.txt; \
    if grep 'not found' report.txt; then exit 1; fi; \
    vgr --version > report.txt; \
    vgr devices >> report.txt; \
    grep -q 'Portable Computing' report.txt; \
    export VGR_DEVICE=pocl; \
    vgr synth layers -o clip --size 64x48 --frames 6 >> report.txt 2>&1; \
    vgr prep clip -o scene >> report.txt 2>&1; \
    vgr fit scene -o model --iters 20 --checkpoint-every 10 >> report.txt 2>&1; \
    for f in scene/scene.json model/summary.json model/model/model.json model/checkpoint/state.json \
             model/render_mid.png model/log.jsonl; do \
        test -s "$f" || { echo "missing: $f" >> report.txt; exit 1; }; done; \
    grep -Eq '"psnr": [0-9]+[.][0-9]+' model/summary.json; \
    grep -E '"(psnr|ssim|gaussians)"' model/summary.json >> report.txt; \
    echo "container check passed" >> report.txt

# --- final -----------------------------------------------------------------------------------------------
FROM runtime
COPY --from=test /check/report.txt /usr/local/share/vgr/container-check.txt
