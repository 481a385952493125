"""Plain references the JAX trial is tested against: the law and machine in NumPy
(`law`), and the whole trial in NumPy + MuJoCo C (`serial`)."""
