"""fsr: the flexible space robot in plain numpy (model, controllers' math) and the FMU support.

Every module except `fmi_support` is free of FMI; the FMUs in fmus/*/ declare variables and
call these functions. `master build` copies this package into every FMU it builds.
"""
