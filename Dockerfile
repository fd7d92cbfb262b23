# vgr on Debian 12 with the PoCL CPU device: built with the same install and build scripts as the README.
FROM debian:12
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends ca-certificates && rm -rf /var/lib/apt/lists/*
WORKDIR /src/vgr
COPY . .
RUN scripts/install-deps.sh && BUILD_TYPE=Release CMAKE_ARGS=-DVGR_BUILD_TESTS=OFF scripts/build.sh \
    && cmake --install build --prefix /usr/local && rm -rf /var/lib/apt/lists/*
ENV RUSTICL_ENABLE=llvmpipe
ENTRYPOINT ["vgr"]
CMD ["devices"]
