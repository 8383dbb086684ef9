"""The continuum reference: the string method on the continuum free energy."""
