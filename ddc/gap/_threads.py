"""Threads for independent candidate fits (jitted MJX calls release the GIL)."""
from __future__ import annotations


def fit_threads(n: int = 0) -> int:
    """Threads for the candidate fits: ``n``, or for ``n = 0`` the CPU cores this process may use
    (``os.sched_getaffinity``), at most 4. On the CPU backend never more than
    ``ddc._xla_flags.max_threads()``: as many threads in batched LAPACK calls as the XLA pool has
    workers deadlock (see that module)."""
    import jax

    from ddc import _xla_flags

    want = int(n) if n > 0 else max(1, min(_xla_flags.cpu_cores(), 4))
    return min(want, _xla_flags.max_threads()) if jax.default_backend() == "cpu" else want


def map_threads(fn, items, workers: int, bar=None, first_alone: bool = True) -> dict:
    """``{item: fn(item)}``: the first item alone (``first_alone``), then ``workers`` calls at a time
    in threads (jitted calls release the GIL); the first exception is raised once the running calls
    end. ``bar``: a tqdm bar to advance."""
    out = {}

    def done(it, value):
        out[it] = value
        if bar is not None:
            bar.update(1)

    # the first call alone: the candidates share most compiled simulators, and two threads
    # compiling the same function at once would each pay for it
    if workers <= 1:
        head, rest = items, []
    elif first_alone:
        head, rest = items[:1], items[1:]
    else:
        head, rest = [], items
    for it in head:
        done(it, fn(it))
    if rest:
        from concurrent.futures import ThreadPoolExecutor, as_completed

        with ThreadPoolExecutor(max_workers=workers) as ex:
            futs = {ex.submit(fn, it): it for it in rest}
            try:
                for f in as_completed(futs):
                    done(futs[f], f.result())
            except BaseException:
                for f in futs:
                    f.cancel()  # the queued fits; the running ones end before the error propagates
                raise
    if bar is not None:
        bar.close()
    return out
