# objectworld service image: API, worker and scheduler all run from it (see docker-compose.yml).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 VENV=/opt/venv PATH=/opt/venv/bin:$PATH
# make: the image installs exactly as a developer does (`make install`); libgomp1: open3d.
RUN apt-get update && apt-get install -y --no-install-recommends make libgomp1 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md Makefile ./
COPY api api
COPY models models
COPY service service
COPY worker worker
COPY migrations migrations
COPY sim sim
COPY bench bench
# the Makefile's install target: libusb-1.0-0 for open3d (apt), a venv, the package
RUN make install VENV=/opt/venv && rm -rf /var/lib/apt/lists/* /root/.cache

RUN useradd --create-home objectworld && mkdir /data && chown objectworld /data
USER objectworld
# the embedded database (used when OBJECTWORLD_MONGODB_URI is empty) keeps its files here
ENV OBJECTWORLD_DATA_DIR=/data
VOLUME /data
EXPOSE 8000
CMD ["objectworld", "up", "--host", "0.0.0.0"]
