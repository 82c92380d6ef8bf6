"""Labels: MannersDB scene features, the norm model, simulated raters."""
