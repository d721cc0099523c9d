# manhattan-mesh: the command line in a container.
#   docker build -t manhattan-mesh .
#   docker run --rm --user "$(id -u):$(id -g)" -v "$PWD:/data" manhattan-mesh \
#       reconstruct /data/scan.ply --out /data/out
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# pymeshlab (detail meshes) loads libGL.so.1; the slim image has no OpenGL.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libgl1 \
    && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin manhattan

WORKDIR /src
COPY pyproject.toml README.md ./
COPY core ./core
COPY exporters ./exporters
COPY service ./service
RUN pip install . && rm -rf /src/build

USER manhattan
WORKDIR /home/manhattan

ENTRYPOINT ["manhattan-mesh"]
# Issue 5 (the HTTP service) switches this to CMD ["serve"], with EXPOSE and a
# HEALTHCHECK; until then the image runs the command line and shows its help.
CMD ["--help"]
