"""The FMU sources: one folder per FMU with its script fsr_<name>.py, and the shared package
`fsr`. Shipped as the package data fsr_cosim.fmu_scripts, which `master build` builds from."""
