"""The study app's widgets: allele controls, robot view, environment panel, tutorial guide."""
