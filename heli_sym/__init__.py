"""heli-sym: symbolic modelling, analysis and C code generation of the 3-DOF VARIO
helicopter under the global RBF neural controller of Jiang, Yang, Dai and Ren."""

__version__ = "0.1.0"
