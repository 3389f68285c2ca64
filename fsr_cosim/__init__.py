"""The flexible space robot's studies on the generic master: the FMU build, the run metrics
and the docking verdict, sweeps, the stability map and Monte Carlo on Dask, the flight
studies and the loop analyses, the paper's figures and the findings writer."""
