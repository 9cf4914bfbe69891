"""Ground floor of dgmem: config, errors, image helpers and interfaces shared by every service.

Nothing here imports a service package; everything else may import this.
"""
