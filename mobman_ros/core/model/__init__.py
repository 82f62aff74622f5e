"""The robot model: model files (planar links or a URDF chain) read into one chain model (robot), its chain
(chain) and the shared parsing of the schema (spec)."""
