# tomoscope: the dashboard and REST API with the shipped default error database.
#   docker build -t tomoscope .
#   docker run -p 8000:8000 -e TOMOSCOPE_TOKEN=change-me tomoscope
# Bound to 0.0.0.0 inside the container, the endpoints that start work or accept uploads require
# "Authorization: Bearer $TOMOSCOPE_TOKEN" (see docs/operations.md).
FROM python:3.11-slim AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY pyproject.toml README.md ./
COPY backend ./backend
COPY frontend ./frontend
COPY data ./data
# tomoscope/data and tomoscope/frontend link to the top-level folders: the wheel gets the files
RUN pip wheel --wheel-dir /wheels .

FROM python:3.11-slim
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 \
    NUMBA_CACHE_DIR=/home/tomoscope/.cache/numba \
    TOMOSCOPE_STATE_DIR=/home/tomoscope/state
RUN useradd --create-home --uid 10001 tomoscope
COPY --from=build /wheels /wheels
RUN pip install --no-index --find-links /wheels tomoscope && rm -rf /wheels
USER tomoscope
WORKDIR /home/tomoscope
# compile every kernel of the engine's default path once, into the user's numba cache, so that
# no request pays the compilation (the server's background warm-up then loads it in ~1 s)
RUN tomoscope warm-up
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD python -c "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health', timeout=4).status == 200 else 1)"
CMD ["tomoscope", "serve", "--host", "0.0.0.0", "--port", "8000"]
