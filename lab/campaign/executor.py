"""Where many in-process runs go: one ``concurrent.futures`` executor for `lab campaign` and
`lab tune`, a local process pool or a Dask cluster.

``--workers N`` runs N processes on this machine (1: in this process; 0: one per CPU this
process may use); ``--cluster tcp://HOST:8786`` submits to a ``dask.distributed`` scheduler
and its workers (``Client.get_executor``), each of which must run this very lab: a worker
that cannot import it, or whose lab's sources differ from this one's, is refused by name
before anything runs. A run's result does not depend on where it ran.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from contextlib import contextmanager
from typing import Any

from lab.errors import ConfigError

CONNECT_TIMEOUT_S = 30.0  # how long --cluster waits for its scheduler and a first worker


class Serial(Executor):
    """Runs each call in this process when it is submitted (``--workers 1``)."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        future: Future[Any] = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:
            if isinstance(exc, KeyboardInterrupt | SystemExit):
                raise
            future.set_exception(exc)
        return future


def workers(count: int) -> int:
    """The processes ``--workers count`` stands for (0: one per CPU this process may use)."""
    if count < 0:
        raise ConfigError(f"--workers must be >= 0, got {count}")
    return count or len(os.sched_getaffinity(0))


@contextmanager
def executor(count: int = 0, cluster: str | None = None) -> Iterator[Executor]:
    """The executor of ``--workers count`` or ``--cluster ADDRESS``; ConfigError naming the
    address for a scheduler that does not answer, no worker, or a worker refused."""
    if cluster is not None:
        with _cluster(cluster) as ex:
            yield ex
        return
    n = workers(count)
    if n == 1:
        yield Serial()
        return
    pool = ProcessPoolExecutor(n, initializer=_ignore_interrupts)
    try:
        yield pool
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def _ignore_interrupts() -> None:
    """A pool worker leaves Ctrl-C to the process that submits: that one stops the pool,
    and what its workers are running ends with them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def _cluster(address: str) -> Iterator[Executor]:
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - a dependency of the main install
        raise ConfigError("--cluster needs dask's distributed (pip install distributed)") from None
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"--cluster {address}: no scheduler answers ({exc})") from None
    try:
        try:
            client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
        except TimeoutError:
            raise ConfigError(f"--cluster {address}: no worker joined the scheduler") from None
        check(client.run(sources, on_error="return"), address)
        yield client.get_executor(pure=False)
    finally:
        client.close()


def check(found: dict[str, Any], address: str) -> None:
    """ConfigError naming the first worker (of ``found``: address -> what :func:`sources` gave
    there) that cannot import lab or runs other sources of it than this process."""
    mine = sources()
    for worker, theirs in sorted(found.items()):
        if isinstance(theirs, BaseException) or theirs is None:
            why = f" ({type(theirs).__name__}: {theirs})" if theirs is not None else ""
            raise ConfigError(f"--cluster {address}: worker {worker} cannot import this lab{why}")
        if (theirs[0], theirs[2]) != (mine[0], mine[2]):  # where it lives may differ
            raise ConfigError(
                f"--cluster {address}: worker {worker} runs lab {theirs[0]} from"
                f" {theirs[1]} ({theirs[2]}), not this lab {mine[0]} ({mine[2]}):"
                " install the same lab on every worker"
            )


def sources() -> tuple[str, str, str] | None:
    """This interpreter's lab: its version, where it is, and a digest of its sources (None
    if it has none). Run on each worker too: one without this lab cannot unpickle it."""
    import hashlib
    import importlib.util
    from importlib.metadata import PackageNotFoundError, version
    from pathlib import Path

    spec = importlib.util.find_spec("lab")
    if spec is None or spec.origin is None:
        return None
    root = Path(spec.origin).parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*")):
        if path.suffix in (".py", ".toml", ".eds") and "__pycache__" not in path.parts:
            digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    try:
        release = version("lab")
    except PackageNotFoundError:
        release = "(not installed)"
    return release, str(root), digest.hexdigest()[:12]
