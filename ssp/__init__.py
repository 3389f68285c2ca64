"""The scenario folders (SystemStructure.ssd and .ssv files, written by make_scenarios.py).
Shipped as the package data fsr_cosim.scenarios, which `master build` packs."""
