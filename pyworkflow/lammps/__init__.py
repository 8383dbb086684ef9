"""LAMMPS: the particle session and the engines that evaluate images at fixed positions."""
