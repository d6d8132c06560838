"""The live viewer: a meshcat server on 127.0.0.1 in a child process, and the scene shown through it.

:class:`LiveViewer` starts the server (:mod:`pinadapt.viewer.server`), whose HTTP/websocket and ZeroMQ sockets
listen on a loopback address only, shows poses with :meth:`LiveViewer.display` and plays motions with
:meth:`LiveViewer.play`; :meth:`LiveViewer.close` (or leaving its ``with`` block) stops the server process.
"""

from __future__ import annotations

import time
import weakref
from typing import Any

import numpy as np

from .commands import import_meshcat
from .options import ViewerError, ViewOptions, view_options
from .scene import Scene, check_motion, check_playback, configs, resample, result_motion


def _make_window(zmq_url: str, web_url: str, timeout: float):
    import_meshcat()
    import zmq
    from meshcat.visualizer import ViewerWindow

    class _Window(ViewerWindow):
        """meshcat's client window with time-outs (a dead server raises instead of hanging) and a close()."""

        def __init__(self):
            self.server_proc = None
            self.zmq_url = zmq_url
            self.web_url = web_url
            self.connect_zmq()

        def connect_zmq(self):
            self.zmq_socket = self.context.socket(zmq.REQ)
            self.zmq_socket.setsockopt(zmq.LINGER, 0)
            self.zmq_socket.setsockopt(zmq.RCVTIMEO, int(timeout * 1000))
            self.zmq_socket.setsockopt(zmq.SNDTIMEO, int(timeout * 1000))
            self.zmq_socket.connect(self.zmq_url)

        broken = False

        def _call(self, fn, *args):
            if self.broken:
                raise ViewerError(f"the meshcat server at {self.zmq_url} stopped answering")
            try:
                return fn(*args)
            except zmq.Again as exc:
                self.broken = True  # a REQ socket that missed its reply cannot send again
                raise ViewerError(f"the meshcat server at {self.zmq_url} did not answer within {timeout:g} s") from exc

        def send(self, command):
            return self._call(super().send, command)

        def get_scene(self):
            return self._call(super().get_scene)

        def close(self):
            self.zmq_socket.close(linger=0)

    return _Window()


class LiveViewer:
    """A meshcat viewer in the browser, served from 127.0.0.1 only, showing a robot and its reference ghost.

    Parameters
    ----------
    robot : RobotModel
    host : IPv4 loopback address the server listens on (HTTP/websocket and ZeroMQ); nothing else is accepted
    port : HTTP port (None: the first free one from 7000, as meshcat does)
    zmq_port : ZeroMQ port (None: the first free one from 6000)
    open : open :attr:`url` in the default web browser
    timeout : seconds to wait for the server to start and for each answer
    options : ViewOptions of the scene (ghost, ghost_opacity, ghost_color, trails, trail_frame, camera_direction);
        keyword arguments of the same names override its fields

    Use it as a context manager, or call :meth:`close`, which stops the server process; a viewer that is garbage
    collected or left at interpreter exit is closed too, and the server stops by itself when its parent dies.

    >>> with LiveViewer(load_robot("puma3")) as v:              # doctest: +SKIP
    ...     print(v.url)
    ...     v.play(t, q, q_ref, speed=0.5, loop=True)
    ...     input("press Enter to stop")
    """

    def __init__(
        self,
        robot,
        *,
        host: str = "127.0.0.1",
        port: int | None = None,
        zmq_port: int | None = None,
        open: bool = False,
        timeout: float = 30.0,
        options: ViewOptions | None = None,
        **overrides: Any,
    ):
        from .. import validation as val
        from . import server

        o = view_options(options, overrides, "LiveViewer")
        meshcat = import_meshcat()
        self.host = server.loopback_host(host)
        http_port = 0 if port is None else int(val.scalar("port", port, low=1, high=65535))
        zport = 0 if zmq_port is None else int(val.scalar("zmq_port", zmq_port, low=1, high=65535))
        timeout = val.scalar("timeout", timeout, low=0.0, low_open=True)
        self._proc, self.zmq_url, self.url = server.start_server(self.host, http_port, zport, timeout)
        self._finalizer = weakref.finalize(self, server.stop_process, self._proc)
        self._window = None
        self.robot = robot
        try:
            self._window = _make_window(self.zmq_url, self.url, timeout)
            self.vis = meshcat.Visualizer(window=self._window)
            self._scene = Scene(self.vis, robot, o)
        except BaseException:
            self.close()
            raise
        if open:
            import webbrowser

            webbrowser.open(self.url, new=2)

    # -------------------------------------------------------------- lifecycle
    @property
    def pid(self) -> int:
        """Process id of the meshcat server."""
        return self._proc.pid

    @property
    def closed(self) -> bool:
        return self._proc.poll() is not None

    def close(self) -> None:
        """Stop the server process (idempotent)."""
        if self._window is not None:
            self._window.close()
            self._window = None
        self._finalizer()

    def __enter__(self) -> LiveViewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self.closed else self.url
        return f"LiveViewer({getattr(self.robot, 'name', '?')!r}, {state})"

    def _check_open(self) -> None:
        if self._window is None or self.closed:
            raise ViewerError("the viewer is closed")
        if self._window.broken:
            raise ViewerError(f"the meshcat server at {self.zmq_url} stopped answering")

    # -------------------------------------------------------------- showing
    def display(self, q, q_ref=None) -> None:
        """Show the robot at ``q`` and, if given, the reference ghost at ``q_ref`` (stops any animation)."""
        self._check_open()
        _, qq, qr = check_motion(self.robot, [0.0], q, q_ref)  # one configuration each
        self._scene.display(qq[0], None if qr is None else qr[0])

    def set_trails(self, q=None, q_ref=None) -> None:
        """Draw the end-effector paths of the configurations ``q`` (actual) and ``q_ref`` (reference)."""
        self._check_open()
        q = None if q is None else configs(self.robot, "q", q)
        q_ref = None if q_ref is None else configs(self.robot, "q_ref", q_ref)
        self._scene.set_trails(q, q_ref)

    def frame(self, q) -> None:
        """Centre the view on the robot over the configurations ``q`` (nq,) or (N, nq)."""
        self._check_open()
        self._scene.frame(configs(self.robot, "q", q))

    def play(
        self,
        t,
        q,
        q_ref=None,
        *,
        speed: float = 1.0,
        loop: bool = False,
        fps: float = 30.0,
        stream: bool = False,
        trails: bool = True,
        reframe: bool = True,
    ) -> None:
        """Play a motion.

        By default the motion goes to the browser as a meshcat animation (the call returns at once; the browser
        plays it, and replays it when the page is reloaded). With ``stream=True`` this call sends the poses itself
        in real time and returns when the motion ends (with ``loop=True``: on KeyboardInterrupt).

        Parameters
        ----------
        t, q, q_ref : as in :func:`write_html`
        speed : simulated seconds per second of playback
        loop : play over and over
        fps : key frames (or, when streaming, poses) per second of playback
        trails : draw the end-effector paths of the motion
        reframe : centre the view on the motion
        """
        self._check_open()
        t, q, q_ref = check_motion(self.robot, t, q, q_ref)
        speed, fps = check_playback(speed, fps)
        sc = self._scene
        if reframe:
            sc.frame(q if q_ref is None else np.vstack([q, q_ref]))
        sc.set_trails(q, q_ref) if trails else sc.set_trails(None, None)
        if not stream:
            sc.display(q[0], None if q_ref is None else q_ref[0])
            if len(t) > 1:
                sc.animate(t, q, q_ref, speed=speed, fps=fps, loop=loop)
            return
        times = np.arange(t[0], t[-1], speed / fps)
        times = np.append(times, t[-1]) if len(times) == 0 or times[-1] < t[-1] else times
        qs = resample(self.robot.model, t, q, times)
        qrs = None if q_ref is None else resample(self.robot.model, t, q_ref, times)
        try:
            while True:
                start = time.perf_counter()
                for k in range(len(times)):
                    delay = start + (times[k] - t[0]) / speed - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
                    sc.display(qs[k], None if qrs is None else qrs[k])
                if not loop:
                    break
        except KeyboardInterrupt:
            return

    def static_html(self) -> str:
        """The current scene as one HTML page (meshcat's ``static_html``, asked of the server)."""
        self._check_open()
        return self.vis.static_html()


def view_result(
    result,
    robot=None,
    *,
    speed: float = 1.0,
    loop: bool = True,
    fps: float = 30.0,
    measured: bool = False,
    viewer: LiveViewer | None = None,
    open: bool = False,
    **viewer_kwargs,
) -> LiveViewer:
    """Play a :class:`~pinadapt.result.SimulationResult` in a :class:`LiveViewer` and return the viewer.

    ``robot`` is a RobotModel, a name for :func:`~pinadapt.model.load_robot`, or None for ``result.robot``.
    The robot is drawn at the plant's true state ``q_true`` (``measured=True``: at the measured ``q``), the ghost at
    ``q_ref``; a diverged run is shown up to its last finite sample. Pass ``viewer`` to reuse a running viewer;
    otherwise a new one is started (close it, or use it in a ``with`` block).
    """
    robot, t, q, q_ref = result_motion(result, robot, measured)
    own = viewer is None
    if viewer is None:
        viewer = LiveViewer(robot, open=open, **viewer_kwargs)
    try:
        viewer.play(t, q, q_ref, speed=speed, loop=loop, fps=fps)
    except BaseException:
        if own:
            viewer.close()
        raise
    return viewer
