"""A MuJoCo simulator of forest sites and a Husky-like robot that writes real recordings."""
