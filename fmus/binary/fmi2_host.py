"""The Python half of the project's FMI 2.0 binary (fsr_fmi2.c, beside this file).

fsr_fmi2.c calls these functions with the GIL held; everything else it does in C. Each FMU
carries this module under a name of its own build (see fsr_cosim.fmi_binary), so FMUs in one
process never share it. The slave is a pythonfmu ``Fmi2Slave``; the binary reads and writes
its Real variables directly in ``slave.fmi_real_buffer`` (a float64 array indexed by value
reference) when the slave has one, except those in ``slave.fmi_real_read_hooks`` (value
references whose getter computes the value: read through ``get_real``).
"""
import importlib
import os
from array import array
import sys
import traceback
from pathlib import Path

# the variable table: one byte per value reference (fsr_fmi2.c reads the same numbers)
REAL, INTEGER, BOOLEAN, STRING = 1, 2, 3, 4
SET_BEFORE_STEPS, SET_DURING_STEPS, READ_BY_PYTHON = 0x10, 0x20, 0x40
TYPES = {"Real": REAL, "Integer": INTEGER, "Boolean": BOOLEAN, "String": STRING}
METHODS = {REAL: "real", INTEGER: "integer", BOOLEAN: "boolean"}
FORMATS = {REAL: "d", INTEGER: "i", BOOLEAN: "i"}
CONVERT = {REAL: float, INTEGER: int, BOOLEAN: bool}


def prepare(site_packages: str) -> None:
    """When an FMU's binary started this interpreter: the site-packages of the python it was
    started for (os.pathsep-separated, from `probe`) first on sys.path, their .pth files read."""
    import site
    before = list(sys.path)
    for folder in filter(None, site_packages.split(os.pathsep)):
        site.addsitedir(folder)
    sys.path[:] = [p for p in sys.path if p not in before] + before


def probe() -> None:
    """What fsr_fmi2.c needs to know of this interpreter before it starts it in a host without
    Python, as key=value lines ending in done=1: the version, the shared libpython, the home
    (the standard library), the site-packages, and what rules it out (`problem`, if anything).
    Run as `python -I fmi2_host.py`: the environment's PYTHON* variables count as little here
    as in the interpreter the binary starts, which is isolated."""
    import site
    import sysconfig
    config = sysconfig.get_config_var
    folder = config("LIBDIR") or ""
    libraries = [os.path.join(where, name) for name in (config("INSTSONAME"), config("LDLIBRARY"))
                 if name and ".so" in name for where in (folder, os.path.join(folder, config("MULTIARCH") or ""))]
    library = next((path for path in libraries if os.path.isfile(path)), "")
    problems = [] if library else ["it has no shared libpython (built without --enable-shared)"]
    try:
        import numpy  # noqa: F401 (the one package the FMUs need)
    except Exception as error:  # whatever stops it: not installed, built for another Python
        problems.append(f"numpy cannot be imported ({type(error).__name__}: {error})")
    home = sys.base_prefix if sys.base_prefix == sys.base_exec_prefix else f"{sys.base_prefix}:{sys.base_exec_prefix}"
    print(f"version={sys.version_info[0]}.{sys.version_info[1]}", f"libpython={library}", f"home={home}",
          f"site={os.pathsep.join(site.getsitepackages())}", f"problem={'; '.join(problems)}", "done=1", sep="\n")


def slave_module(module_name: str):
    """The FMU's module. Another extraction of the same build imported it first when it is in
    sys.modules already (the same code); if that folder is gone (a host removed it after its
    run), every module of the build is imported again from this one, since they may still read
    their files (compiled kernels)."""
    module = sys.modules.get(module_name)
    if module is not None and not os.path.exists(module.__file__):
        suffix = "_" + module_name.rsplit("_", 1)[1]  # the build's digest, in every module name
        for name in [name for name in sys.modules if name.split(".")[0].endswith(suffix)]:
            del sys.modules[name]
        importlib.invalidate_caches()
    return importlib.import_module(module_name)


def instantiate(module_name: str, class_name: str, instance_name: str, resources: str, visible: int):
    """A new slave -> (slave, variable table (bytes), Real buffer or None, log queue, names)."""
    slave_class = getattr(slave_module(module_name), class_name)
    slave = slave_class(instance_name=instance_name, resources=resources, visible=bool(visible))
    size = max(slave.vars, default=-1) + 1
    table, names = bytearray(size), [""] * size
    hooks = set(getattr(slave, "fmi_real_read_hooks", ()))
    buffer = getattr(slave, "fmi_real_buffer", None)
    if buffer is not None and not (buffer.dtype == "float64" and buffer.flags.c_contiguous and buffer.flags.writeable):
        raise TypeError(f"{class_name}.fmi_real_buffer must be a writable C-contiguous float64 array")
    for vr, variable in slave.vars.items():
        kind = next((TYPES[c.__name__] for c in type(variable).__mro__ if c.__name__ in TYPES), 0)
        if kind == STRING:
            raise TypeError(f"{class_name}.{variable.name}: String variables are not supported by this FMU's binary")
        causality, variability = variable.causality.name, variable.variability.name
        flags = kind
        if causality in ("parameter", "input") and variability != "constant":
            flags |= SET_BEFORE_STEPS
        if causality == "input" or (causality == "parameter" and variability == "tunable"):
            flags |= SET_DURING_STEPS
        if kind == REAL and (buffer is None or vr in hooks):
            flags |= READ_BY_PYTHON
        if kind == REAL and buffer is not None and vr >= buffer.size:
            raise ValueError(f"{class_name}: Real value reference {vr} is outside fmi_real_buffer")
        table[vr], names[vr] = flags, variable.name
    return slave, bytes(table), buffer, slave._get_log_queue(), tuple(names)


def get_values(slave, kind: int, references: memoryview, values: memoryview) -> None:
    """values[:] = the slave's values of `references` (pythonfmu's get_<type>)."""
    found = getattr(slave, f"get_{METHODS[kind]}")(references.cast("I").tolist())
    values.cast(FORMATS[kind])[:] = array(FORMATS[kind], [CONVERT[kind](v) for v in found])


def set_values(slave, kind: int, references: memoryview, values: memoryview) -> None:
    """The slave's `references` = values (pythonfmu's set_<type>)."""
    convert = CONVERT[kind]
    getattr(slave, f"set_{METHODS[kind]}")(references.cast("I").tolist(),
                                            [convert(v) for v in values.cast(FORMATS[kind])])


def drain(queue: list) -> list:
    """pythonfmu's log queue as [(status, category, message)], emptied."""
    messages = [(int(m.status), str(m.category or ""), str(m.msg)) for m in queue]
    del queue[:]
    return messages


def describe(error: BaseException, trace) -> str:
    """An exception as one line: its type, message and where it was raised."""
    text = " ".join(f"{type(error).__name__}: {error}".split())
    frames = traceback.extract_tb(trace if trace is not None else error.__traceback__)
    if frames:
        text += f" ({Path(frames[-1].filename).name}:{frames[-1].lineno})"
    return text


if __name__ == "__main__":
    probe()
