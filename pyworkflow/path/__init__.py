"""The minimum action path: string, steppers, endpoints, the run loop, saddle checks, action, refinement."""
