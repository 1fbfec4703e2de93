"""Independent references that bonevat's results are checked against."""
