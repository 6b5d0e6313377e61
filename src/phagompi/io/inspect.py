"""``phagompi inspect FILE``: what a checkpoint or snapshot holds."""

from __future__ import annotations

import json

import h5py

from phagompi.core.errors import InputError


def describe_file(path):
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise InputError(f"{path}: not a readable HDF5 file ({exc})") from None
    lines = [f"{path}:"]
    with f:
        a = dict(f.attrs)
        if "format_version" in a:
            scene = json.loads(a["scene"])
            lines.append(f"  checkpoint (format {a['format_version']}, phagompi {a['code_version']}, "
                         f"{'complete' if a.get('complete') else 'INCOMPLETE'})")
            lines.append(f"  t = {a['t']:g} s, step {a['step']}, dt {a['dt']:g} s, scheme {a['scheme']}, "
                         f"{a['dtype']}")
            lines.append(f"  written on {a['ranks']} rank(s), decomposition {a['decomposition']}; "
                         f"observables rows {a['observables_rows']}")
            lines.append(f"  scene {scene['name']} ({scene.get('origin', '?')}): grid {scene['grid']['n']}, "
                         f"dx {scene['grid']['dx']}, {len(scene['particles'])} particle(s)"
                         f"{', substrate' if scene['substrate']['enabled'] else ''}")
        elif "t" in a:
            lines.append(f"  snapshot at t = {a['t']:g} s")
        items = []
        f.visititems(lambda n, o: items.append((n, o)) if isinstance(o, h5py.Dataset) else None)
        for name, d in items:
            extra = f", checksum {d.attrs['checksum']}" if "checksum" in d.attrs else ""
            lines.append(f"  /{name}: {d.shape} {d.dtype}{extra}")
    return "\n".join(lines)
