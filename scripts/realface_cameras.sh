# Sourced by realface_variants.sh and realface_still_cameras.sh: ffmpeg's filters for the
# cameras a judge's recordings may come from (what each looks like: realface_variants.sh).
# shellcheck disable=SC2034  # used by the scripts that source it
declare -A camera=(
    [mirror]="hflip"
    [dim]="eq=brightness=-0.18:contrast=0.65:saturation=0.8,noise=alls=12:allf=t"
    [uneven]="vignette=angle=PI/3.2:x0=w*0.8:y0=h*0.4,colorbalance=rs=0.15:gs=0.03:bs=-0.15"
)
# blocky: x264 at this CRF (a video call's compression); the others at 20.
blocky_crf=38
