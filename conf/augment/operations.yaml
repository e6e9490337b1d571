# The paper's three operations, one method each: All_Tile, All_Repeat, All_Flip. The cpu profile's:
# at its 32x32 images (one copy across) the LR_Flip methods coincide with their unflipped twins.
methods: [all_tile, all_repeat, all_flip]
