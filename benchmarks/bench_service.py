"""HTTP service throughput and latency, against the bare CLI doing the same work.

    python benchmarks/bench_service.py [--data ../shared/data/cmu] [--clip 02_01]
                                       [--workers N] [--requests 48] [--levels 1,4,16]
    python benchmarks/bench_service.py --access [--requests 2000] [--levels 4]

Starts a real ``kaihara-kf serve`` server (uvicorn, loopback, N render workers) and
drives it with 1, 4 and 16 concurrent httpx clients: ``POST /v1/keyframes`` and
``POST /v1/summaries?scene=thumbnail`` (and the upload page, ``POST /?scene=thumbnail``,
which answers the sheet inline in HTML with its table and JSON). Prints requests per second and p50/p95
latency per level. The baseline, measured in the same run on the same machine, is the
bare CLI for the same work: ``kaihara-kf select --json`` and ``kaihara-kf thumbnail``
on the same clip, one process per call (what a CI job shelling out pays), plus the
CLI's throughput when as many of those processes run side by side as the server has
workers.

``--access`` measures instead what the access layer costs per request, on the cheapest
route, against the same server without tokens in the same run (see :func:`access_overhead`).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import secrets
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PY = sys.executable

_LAUNCH = """
import json, socket, sys
from kaihara_kf.service import serve
serve(sock=socket.socket(fileno=int(sys.argv[1])), log_level="warning", workers=int(sys.argv[2]),
      **json.loads(sys.argv[3]))
"""


def start_server(workers: int, verify=True, **options) -> tuple[subprocess.Popen, str]:
    import httpx

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(512)
    scheme = "https" if options.get("certfile") else "http"
    url = f"{scheme}://127.0.0.1:{sock.getsockname()[1]}"
    proc = subprocess.Popen([PY, "-c", _LAUNCH, str(sock.fileno()), str(workers), json.dumps(options)],
                            pass_fds=[sock.fileno()], cwd=REPO, stdout=subprocess.DEVNULL)
    sock.close()
    end = time.monotonic() + 120
    while time.monotonic() < end:
        try:
            h = httpx.get(f"{url}/healthz", timeout=2, verify=verify).json()
            if h["workers"]["alive"] == workers:
                return proc, url
        except (httpx.HTTPError, ValueError, KeyError):
            pass
        if proc.poll() is not None:
            raise SystemExit(f"server exited with status {proc.returncode}")
        time.sleep(0.2)
    proc.kill()
    raise SystemExit("server did not come up")


async def drive(url: str, path: str, params: dict, files: dict, concurrency: int, n: int) -> tuple[float, list]:
    import httpx

    latencies: list[float] = []
    todo = iter(range(n))

    async def client(c):
        for _ in todo:
            t0 = time.perf_counter()
            r = await c.post(path, params=params, files=files)
            latencies.append(time.perf_counter() - t0)
            if r.status_code != 200:
                raise SystemExit(f"{path}: {r.status_code} {r.text[:200]}")

    async with httpx.AsyncClient(base_url=url, timeout=600, limits=httpx.Limits(max_connections=concurrency)) as c:
        await c.post(path, params=params, files=files)  # warm: workers' first job pays GL setup
        t0 = time.perf_counter()
        await asyncio.gather(*(client(c) for _ in range(concurrency)))
        wall = time.perf_counter() - t0
    return wall, latencies


def pct(values: list, q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, max(0, int(round(q * (len(values) - 1)))))]


def cli_times(argv: list, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, cwd=REPO)
        out.append(time.perf_counter() - t0)
    return out


def cli_parallel_rps(argv: list, parallel: int, n: int) -> float:
    t0 = time.perf_counter()
    with ThreadPoolExecutor(parallel) as pool:
        list(pool.map(lambda _: subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, cwd=REPO), range(n)))
    return n / (time.perf_counter() - t0)


def access_overhead(n: int, concurrency: int, rounds: int = 5) -> int:
    """Cost of the access layer on the cheapest route (GET /v1/scenes), same run, one worker:
    no tokens; a bearer token (of 20 in the file); that plus a rate limit and a per-client
    limit; and that over HTTPS (keep-alive, so the handshake is paid once per client)."""
    import ssl

    with tempfile.TemporaryDirectory() as tmp:
        tokens = Path(tmp) / "tokens"
        secret = secrets.token_urlsafe(32)
        others = "".join(f"client{i}: {secrets.token_urlsafe(32)}\n" for i in range(19))
        tokens.write_text(others + f"bench: {secret}\n")
        tokens.chmod(0o600)
        verify = True
        tls = {}
        try:
            import trustme

            ca = trustme.CA()
            ca.issue_cert("127.0.0.1").private_key_and_cert_chain_pem.write_to_path(str(Path(tmp) / "kf.pem"))
            verify = ssl.create_default_context()
            ca.configure_trust(verify)
            tls = {"certfile": str(Path(tmp) / "kf.pem")}
        except ImportError:
            print("(no trustme: the HTTPS row is left out)")
        layer = access_layer_cost(tokens, secret)
        auth = {"tokens_file": str(tokens)}
        limits = dict(auth, rate=1e6, per_client=64)
        cases = [("no tokens", {}, {}), ("bearer token", auth, {"Authorization": f"Bearer {secret}"}),
                 ("token + rate + per-client", limits, {"Authorization": f"Bearer {secret}"})]
        if tls:
            cases.append(("token + limits over HTTPS", dict(limits, **tls), {"Authorization": f"Bearer {secret}"}))
        servers = []
        try:
            for name, options, headers in cases:
                servers.append((name, headers, *start_server(1, verify=verify if "certfile" in options else True,
                                                             **options)))
            # Rounds interleave the servers, so load from elsewhere on the machine falls on
            # all of them alike; each figure is the median of its rounds.
            runs: dict = {name: [] for name, *_ in servers}
            for _ in range(rounds):
                for name, headers, _proc, url in servers:
                    runs[name].append(asyncio.run(_hammer(url, headers, verify, n, concurrency)))
        finally:
            for _name, _headers, proc, _url in servers:
                proc.terminate()
                proc.wait(timeout=30)
    print(f"GET /v1/scenes, {n} requests x {rounds} interleaved rounds, {concurrency} keep-alive clients, "
          "1 server process each")
    print(f"{'access':28s} {'req/s':>8s} {'p50 ms':>8s} {'p95 ms':>8s} {'vs none':>8s}")
    medians = {name: [statistics.median(r[i] for r in rs) for i in range(3)] for name, rs in runs.items()}
    base = medians[cases[0][0]][0]
    for name, (rps, p50, p95) in medians.items():
        print(f"{name:28s} {rps:8.0f} {p50 * 1e3:8.2f} {p95 * 1e3:8.2f} {rps / base:7.2f}x")
    print("\nthe access layer alone, in process (20 entries in the tokens file), best of 3:")
    for name, us in layer:
        print(f"  {name:34s} {us:7.1f} us/request")
    return 0


def access_layer_cost(tokens_file: Path, secret: str, n: int = 20000) -> list[tuple[str, float]]:
    """The access layer alone, in this process (no sockets, no load from the network stack):
    microseconds per request, best of three, against the bare app."""
    from kaihara_kf.service.access import AccessControl
    from kaihara_kf.service.auth import TokenStore
    from kaihara_kf.service.limits import JobLimiter, RateLimiter

    async def app(scope, receive, send):
        pass

    async def send(message):
        pass

    def scope(auth: bool) -> dict:
        headers = [(b"host", b"127.0.0.1"), (b"accept", b"*/*")]
        if auth:
            headers.append((b"authorization", f"Bearer {secret}".encode()))
        return {"type": "http", "method": "GET", "path": "/v1/scenes", "headers": headers,
                "state": {"path": "/v1/scenes", "client_address": "127.0.0.1"}}

    async def per_request(layer, auth: bool) -> float:
        t0 = time.perf_counter()
        for _ in range(n):
            await layer(scope(auth), None, send)
        return (time.perf_counter() - t0) / n * 1e6

    store = TokenStore(tokens_file)
    cases = [("bare app", app, False), ("layer, no tokens", AccessControl(app), False),
             ("layer, bearer token", AccessControl(app, store=store), True),
             ("layer, token + rate + per-client",
              AccessControl(app, store=store, rate=RateLimiter(1e9), jobs=JobLimiter(64)), True)]
    return [(name, min(asyncio.run(per_request(layer, auth)) for _ in range(3))) for name, layer, auth in cases]


async def _hammer(url, headers, verify, n, concurrency):
    import httpx

    latencies: list[float] = []
    todo = iter(range(n))

    async def client(c):
        for _ in todo:
            t0 = time.perf_counter()
            r = await c.get("/v1/scenes")
            latencies.append(time.perf_counter() - t0)
            if r.status_code != 200:
                raise SystemExit(f"/v1/scenes: {r.status_code} {r.text[:200]}")

    async with httpx.AsyncClient(base_url=url, headers=headers, verify=verify if url.startswith("https") else True,
                                 limits=httpx.Limits(max_connections=concurrency), timeout=60) as c:
        for _ in range(concurrency):
            await c.get("/v1/scenes")
        t0 = time.perf_counter()
        await asyncio.gather(*(client(c) for _ in range(concurrency)))
        wall = time.perf_counter() - t0
    return len(latencies) / wall, pct(latencies, 0.5), pct(latencies, 0.95)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(REPO.parent / "shared" / "data" / "cmu"))
    ap.add_argument("--clip", default="02_01")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--requests", type=int, default=48, help="requests per endpoint and level")
    ap.add_argument("--levels", default="1,4,16")
    ap.add_argument("--cli-repeat", type=int, default=5)
    ap.add_argument("--access", action="store_true",
                    help="only measure the access layer (tokens, limits, TLS) on GET /v1/scenes")
    args = ap.parse_args()
    if args.access:
        return access_overhead(args.requests, max(int(x) for x in args.levels.split(",")))

    data = Path(args.data)
    amc = data / f"{args.clip}.amc"
    asf = data / f"{args.clip.split('_')[0]}.asf"
    if not amc.is_file() or not asf.is_file():
        raise SystemExit(f"{amc} / {asf} not found (pass --data)")
    files = {"motion": (amc.name, amc.read_bytes()), "skeleton": (asf.name, asf.read_bytes())}
    levels = [int(x) for x in args.levels.split(",")]
    kk = [PY, "-m", "kaihara_kf"]

    print(f"clip {amc.name}; {args.workers} render workers; {args.requests} requests per level; "
          f"{os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as tmp:
        # Baseline first, on an idle machine, like the server runs below.
        sel = cli_times(kk + ["select", "--json", str(amc), "--skeleton", str(asf)], args.cli_repeat)
        thumb_cmd = kk + ["thumbnail", str(amc), "--skeleton", str(asf), "-o", str(Path(tmp) / "t.png")]
        thumb = cli_times(thumb_cmd, args.cli_repeat)
        sel_par = cli_parallel_rps(kk + ["select", "--json", str(amc), "--skeleton", str(asf)], args.workers,
                                   2 * args.workers * 2)
        thumb_par = cli_parallel_rps(thumb_cmd, args.workers, 2 * args.workers)

    proc, url = start_server(args.workers)
    rows = []
    try:
        for name, path, params in [("keyframes", "/v1/keyframes", {}),
                                   ("summaries (thumbnail)", "/v1/summaries", {"scene": "thumbnail"}),
                                   ("upload page (thumbnail)", "/", {"scene": "thumbnail"})]:
            for c in levels:
                wall, lat = asyncio.run(drive(url, path, params, files, c, args.requests))
                rows.append((name, c, len(lat) / wall, pct(lat, 0.5), pct(lat, 0.95)))
    finally:
        proc.terminate()
        proc.wait(timeout=30)

    print()
    print(f"{'endpoint':24s} {'clients':>7s} {'req/s':>8s} {'p50 ms':>8s} {'p95 ms':>8s}")
    for name, c, rps, p50, p95 in rows:
        print(f"{name:24s} {c:7d} {rps:8.1f} {p50 * 1e3:8.1f} {p95 * 1e3:8.1f}")
    print()
    print("bare CLI, same work, one process per call (same run):")
    for name, t, par in [("select --json", sel, sel_par), ("thumbnail", thumb, thumb_par)]:
        print(f"  {name:14s} median {statistics.median(t) * 1e3:8.1f} ms  "
              f"({1 / statistics.median(t):.1f}/s serial, {par:.1f}/s with {args.workers} in parallel)")
    best_k = max(r[2] for r in rows if r[0] == "keyframes")
    best_s = max(r[2] for r in rows if r[0].startswith("summaries"))
    print(f"  service vs CLI at best concurrency: keyframes {best_k / sel_par:.1f}x, "
          f"thumbnail {best_s / thumb_par:.1f}x the CLI's parallel throughput")
    return 0


if __name__ == "__main__":
    sys.exit(main())
