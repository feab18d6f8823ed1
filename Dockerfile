# objectworld service image: API, worker and scheduler all run from it (see docker-compose.yml).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 VENV=/opt/venv PATH=/opt/venv/bin:$PATH
# open3d (CPU) needs libgomp1 and libusb-1.0-0, and its library links libGL, libEGL and
# libX11 even headless, which python:3.11-slim lacks (ImportError: libGL.so.1 otherwise)
RUN apt-get update && apt-get install -y --no-install-recommends \
        libgomp1 libusb-1.0-0 libgl1 libegl1 libx11-6 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY api api
COPY models models
COPY service service
COPY worker worker
COPY migrations migrations
COPY sim sim
COPY bench bench
COPY cli cli
# the package without the test extras, editable so that the world files in sim/ are used
RUN python -m venv /opt/venv && pip install -q --no-cache-dir --upgrade pip \
    && pip install -q --no-cache-dir -e . \
    && python -c "import open3d, cv2, pymongo, fastapi"

RUN useradd --create-home objectworld && mkdir /data && chown objectworld /data
USER objectworld
# the embedded database (used when OBJECTWORLD_MONGODB_URI is empty) keeps its files here
ENV OBJECTWORLD_DATA_DIR=/data
VOLUME /data
EXPOSE 8000
CMD ["objectworld", "up", "--host", "0.0.0.0"]
