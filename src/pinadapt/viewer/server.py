"""The meshcat server bound to one loopback address, and starting and stopping it as a child process.

Run as ``python -m pinadapt.viewer.server HOST HTTP_PORT ZMQ_PORT PARENT_PID`` (a port of 0 lets meshcat pick the
first free one); it prints ``zmq_url=...`` and ``web_url=...`` on stdout, then serves until it is terminated or
its parent process is gone. meshcat 0.3.2's own server calls ``app.listen(port)`` with no address, which serves
HTTP on every interface: this one listens on ``HOST`` only, for both HTTP/websocket and ZeroMQ.
"""

from __future__ import annotations

import ipaddress
import os
import queue
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from ..exceptions import InvalidParameterError
from .options import ViewerError


def loopback_host(host: str) -> str:
    """``host`` as an IPv4 loopback address (``localhost`` is 127.0.0.1); anything else is refused."""
    if host == "localhost":
        return "127.0.0.1"
    try:
        ip = ipaddress.ip_address(host)
    except ValueError as exc:
        raise InvalidParameterError("host", host, "expected an IPv4 loopback address such as 127.0.0.1") from exc
    if not (ip.version == 4 and ip.is_loopback):
        raise InvalidParameterError("host", host, "the viewer serves on an IPv4 loopback address only (127.x.x.x)")
    return str(ip)


def start_server(host: str, port: int, zmq_port: int, timeout: float) -> tuple[subprocess.Popen, str, str]:
    """Start the server process; return it with its ZeroMQ and web URLs once it has printed them.

    Parameters
    ----------
    host : str
        A loopback address (see :func:`loopback_host`).
    port, zmq_port : int
        HTTP and ZeroMQ ports; 0 for the first free one (from 7000 and 6000, as meshcat does).
    timeout : float
        Seconds to wait for the URLs.
    """
    err = tempfile.TemporaryFile()
    args = [sys.executable, "-u", "-m", __name__, host, str(port), str(zmq_port), str(os.getpid())]
    env = dict(os.environ)
    # the child finds this package where the parent found it, after whatever PYTHONPATH already names
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = (env["PYTHONPATH"] + os.pathsep if env.get("PYTHONPATH") else "") + root
    try:
        proc = subprocess.Popen(
            args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err, start_new_session=True, env=env
        )
    except OSError as exc:
        err.close()
        raise ViewerError(f"cannot start the meshcat server: {exc}") from exc
    lines: queue.Queue = queue.Queue()

    def reader():
        for raw in proc.stdout:
            lines.put(raw.decode("utf-8", "replace").strip())
        lines.put(None)

    threading.Thread(target=reader, daemon=True).start()
    urls: dict[str, str] = {}
    deadline = time.monotonic() + timeout
    try:
        while len(urls) < 2:
            try:
                line = lines.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                raise ViewerError(f"the meshcat server did not start within {timeout:g} s") from None
            if line is None:
                proc.wait(timeout=5)
                err.seek(0)
                msg = err.read().decode("utf-8", "replace").strip().splitlines()[-5:]
                raise ViewerError(f"the meshcat server exited with code {proc.returncode}: " + " | ".join(msg))
            key, _, value = line.partition("=")
            if key in ("zmq_url", "web_url"):
                urls[key] = value
    except BaseException:
        stop_process(proc)
        raise
    finally:
        err.close()
    return proc, urls["zmq_url"], urls["web_url"]


def stop_process(proc: subprocess.Popen | None, timeout: float = 5.0) -> None:
    """Terminate ``proc`` (kill it after ``timeout`` seconds) and close its stdout; nothing if it has ended."""
    if proc is None or proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=timeout)
    finally:
        if proc.stdout is not None:
            try:
                proc.stdout.close()
            except OSError:
                pass


def serve(host: str, http_port: int, zmq_port: int, parent: int) -> None:
    """Serve meshcat on ``host`` until terminated or until process ``parent`` is gone (checked every second)."""
    import tornado.ioloop
    from meshcat.servers import zmqserver as z

    class LoopbackBridge(z.ZMQWebSocketBridge):
        def make_app(self):
            app = super().make_app()
            listen = app.listen
            app.listen = lambda port, **kw: listen(port, address=host, **kw)
            return app

    bridge = LoopbackBridge(
        zmq_url=None if zmq_port == 0 else f"tcp://{host}:{zmq_port}",
        host=host,
        port=None if http_port == 0 else http_port,
    )
    sys.stdout.write(f"zmq_url={bridge.zmq_url}\nweb_url={bridge.web_url}\n")
    sys.stdout.flush()
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    os.dup2(null, 2)

    def watch_parent():
        if os.getppid() != parent:  # the Python process that started us is gone
            tornado.ioloop.IOLoop.current().stop()

    tornado.ioloop.PeriodicCallback(watch_parent, 1000).start()
    bridge.run()


if __name__ == "__main__":
    serve(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]))
