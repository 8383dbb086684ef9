"""Physics formulas: kernel, free-energy models, viscosity, lattices, droplet shapes, the forcing's Stokes flow, the mass-penalty criterion."""
