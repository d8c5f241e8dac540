"""The ground every layer of `ftcollide` stands on.

- ``errors``: `CollideError` and its kinds, raised with a message a user can act on;
- ``atomic``: outputs written whole or not at all, inputs never overwritten (`OutputError`);
- ``contract``: the names the data contract fixes (wrench axes, compensation stages);
- ``memory``, ``cache``, ``fused``: the allocator's settings, the compiled kernels' cache folder,
  fused multiply-adds for generated code.

May import: nothing of the package.
"""
