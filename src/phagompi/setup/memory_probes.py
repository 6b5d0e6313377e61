"""How much memory this node and its GPU can still give (the operating system's and CUDA's
word; :func:`phagompi.setup.memory.check_memory` compares the estimate with them)."""

from __future__ import annotations

from pathlib import Path


def available_host_memory():
    """Bytes this node can still give: MemAvailable, or the cgroup's limit minus its usage
    when that is smaller; None where neither can be read."""
    values = []
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                values.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    for limit, usage in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                         ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                          "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            text = Path(limit).read_text().strip()
            if text != "max" and int(text) < 2 ** 60:
                values.append(int(text) - int(Path(usage).read_text().strip()))
            break
        except (OSError, ValueError):
            continue
    return min(values) if values else None


def available_gpu_memory():
    """Free bytes on the current GPU (CuPy's ``memGetInfo``) plus what CuPy's pool holds."""
    import cupy  # noqa: PLC0415

    free, _total = cupy.cuda.runtime.memGetInfo()
    try:
        pool = cupy.get_default_memory_pool()
        free += pool.total_bytes() - pool.used_bytes()
    except AttributeError:
        pass
    return int(free)
