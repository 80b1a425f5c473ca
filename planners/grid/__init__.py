"""Search on the joint grid: the lattice and its build (``lattice``), the compiled search kernel
(``search_kernel``), the lattice planners ``dijkstra``, ``astar`` and ``modified_dijkstra``
(``grid_planners``) and the thesis's 2-D unit-cost grid (``grid2d``)."""
