"""The hand model and its data: the cited literature table (paper_data), the 23 DOFs
(dofs), segment geometry (geometry) and the MuJoCo model built from it (mjcf)."""
