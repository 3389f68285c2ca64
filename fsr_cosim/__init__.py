"""The flexible space robot's studies on the generic master: the FMU build, the run
metrics, the stability map, the paper's figures and the findings writer."""
