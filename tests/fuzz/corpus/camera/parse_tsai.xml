<?xml version="1.0" encoding="UTF-8" standalone="no" ?>
<Camera name="View_001">
	<Geometry width="768" height="576" ncx="576" nfx="576" dx="0.0097" dy="0.0097" dpx="0.0097" dpy="0.0097" />
	<Intrinsic focal="5.6" kappa1="5.2e-03" cx="324.0" cy="290.0" sx="1.0" />
	<Extrinsic tx="-4860" ty="5880" tz="11630" rx="-1.57" ry="0.66" rz="0.82" />
</Camera>
