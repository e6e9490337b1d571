# The cpu profile's two methods: All_Repeat and All_Flip. All_Tile, the third operation, trained
# to 76.0 % against All_Repeat's 90.4 % and All_Flip's 78.1 % (Table 4, fold 0, random folds, the
# cpu profile of 2026-12-14), and each method costs ~4 minutes of `make run`.
methods: [all_repeat, all_flip]
