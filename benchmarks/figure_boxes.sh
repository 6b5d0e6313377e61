# Each built-in scene's box for its figure of the paper, at dx 0.8, and the figure's time
# (docs/reproduction.md): FIGURE_BOX[scene]="grid.n cell.center t_end [extra --set items]",
# "-" where the scene's own value stands.  Sourced by symmetry_checks.sh and top_of_range.sh.
declare -A FIGURE_BOX=(
  [demo]="- - 30"
  [sphere]="[56,56,72] [22.4,22.4,18.4] 400"
  [small-sphere]="[56,56,64] [22.4,22.4,17.6] 400"
  [large-sphere]="[48,48,80] [19.2,19.2,17.6] 400"
  [prolate-tip]="[48,48,76] [19.2,19.2,18.4] 60"  [prolate-side]="[48,48,76] [19.2,19.2,18.4] 60"
  [oblate-bottom]="[48,48,76] [19.2,19.2,18.4] 60"  [oblate-rim]="[48,48,76] [19.2,19.2,18.4] 60"
  [spherocylinder]="[48,48,72] [19.2,19.2,17.6] 15"
  [substrate]="[60,60,56] - 45 particles.0.appear_time=30"
  [two-beads-45]="[64,48,64] - 100"  [two-beads-90]="[64,48,64] - 100"
  [two-beads-180]="[64,48,64] - 100"
)
