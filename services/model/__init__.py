"""The GP-LVM model server: the paper's sensor model, labelled online, persisted, served over zenoh."""
