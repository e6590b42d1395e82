"""Controllers: each is one module implementing a step(measurement) -> rotor forces law."""
