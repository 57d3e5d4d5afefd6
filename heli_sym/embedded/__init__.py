"""The controller and the plant for real targets: C for an embedded computer, sampled-data
simulation and FMUs (docs/embedded.md).

- ``controller``: the sampled controller as C99 sources (``write_controller``), generated from the
  symbolic closed loop, no heap and no static mutable state;
- ``plant``: the plant as C with a fixed-step integrator for held inputs (``write_plant``);
- ``sampled``: the sampled-data closed loop, the embedded controller and the plant (``run_sampled``);
- ``fmu``: FMI 2.0 FMUs of the plant, the controller and the closed loop.
"""
