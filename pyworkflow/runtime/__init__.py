"""Run-time support: MPI context, signals, progress, the compiled helper library."""
