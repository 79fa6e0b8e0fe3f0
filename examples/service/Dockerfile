# kaihara-kf service in a container: Debian's OSMesa for headless rendering, the wheel
# with its render and service extras. Not built by this project's tests (no container
# runtime where they run): see README "HTTP service" for what is tested.
#
#   python -m pip wheel --no-deps -w dist .            # in the repository
#   docker build -f examples/service/Dockerfile -t kaihara-kf .
#   docker run --rm -p 127.0.0.1:8000:8000 kaihara-kf
FROM python:3.11-slim-bookworm

# OSMesa (software GL) and the font the sheets are labelled with; nothing else of X.
RUN apt-get update \
 && apt-get install -y --no-install-recommends libosmesa6 libgl1-mesa-dri fonts-dejavu-core \
 && rm -rf /var/lib/apt/lists/*

COPY dist/kaihara_kf-*.whl /tmp/
RUN pip install --no-cache-dir "$(ls /tmp/kaihara_kf-*.whl)[render,service]" && rm /tmp/kaihara_kf-*.whl

# No root at run time; the service writes nothing to disk (uploads stay in memory).
RUN useradd --system --uid 10001 kaihara
USER kaihara

EXPOSE 8000
# Inside a container 0.0.0.0 is the container's own interface; publish the port to the
# host's loopback (or a private network). To let clients in directly, mount a tokens file
# (mode 600, owned by uid 10001; docker kill -s HUP re-reads it) and name it:
#   docker run -p 8000:8000 -v /etc/kaihara-kf:/run/kf:ro -e KAIHARA_KF_TOKENS_FILE=/run/kf/tokens kaihara-kf
# and for HTTPS append the command with a certificate from the same folder:
#   ... kaihara-kf kaihara-kf serve --host 0.0.0.0 --log-format json --certfile /run/kf/cert.pem --keyfile /run/kf/key.pem
# SIGTERM (docker stop) drains: no new connections, requests in flight get --grace s.
STOPSIGNAL SIGTERM
HEALTHCHECK --interval=30s --timeout=5s CMD python -c "import urllib.request as u; u.urlopen('http://127.0.0.1:8000/healthz', timeout=4)"
CMD ["kaihara-kf", "serve", "--host", "0.0.0.0", "--port", "8000", "--log-format", "json", "--grace", "25"]
