"""Reference checks shared by the tests and the studies (numpy, like numpy.testing)."""
