"""lain: reproduction of "Hierarchical Task Offloading and Trajectory Optimization in Low-Altitude Intelligent Networks via Auction and Diffusion-based MARL"."""
