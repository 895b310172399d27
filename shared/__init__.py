"""Code every edgetrace service uses: key expressions, message schemas, the zenoh bus."""
