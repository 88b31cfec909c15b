// Notched beam in three-point bending with a separate striker, meshed by
// icrit.model.geo.mesh_geo. Units: metres.
//
// The beam is 40 mm long (x from -20 mm to 20 mm) and 10 mm high (y from 0 to 10 mm), with a
// notch at mid-span cut from the bottom: a slot 0.5 mm wide (x from -0.25 mm to 0.25 mm) and
// 3 mm deep (y from 0 to 3 mm) with a flat end. The rectangle x in [-3, 3] mm, y in [0, 8] mm
// around the notch tip (minus the notch) is a surface of its own, to be meshed finer; it shares
// its curves with the rest of the beam (one conforming mesh).
//
// The striker, x in [-2, 2] mm and y in [10, 16] mm, is a separate body: its points are
// distinct from the beam's even where they lie at the same place (x = -2 mm and 2 mm on
// y = 10 mm), so that it shares no node with the beam and contact alone couples them. Do not
// add Coherence or Boolean operations across the two bodies.
//
// Group names used by case files:
//   Physical Surface "zone"          around the notch tip, x in [-3, 3] mm, y in [0, 8] mm
//   Physical Surface "beam"          the rest of the beam
//   Physical Surface "striker"       the striker
//   Physical Curve   "support_left"  x in [-18.5, -17.5] mm on y = 0
//   Physical Curve   "support_right" x in [17.5, 18.5] mm on y = 0
//   Physical Curve   "beam_top"      the whole top edge of the beam, y = 10 mm
//   Physical Curve   "striker_face"  the striker's bottom edge, y = 10 mm
//   Physical Curve   "striker_top"   the striker's top edge, y = 16 mm
//
// No point carries a mesh size: the sizes come from mesh_geo's size and region_sizes.

mm = 1e-3;

// Beam outline and notch, counter-clockwise from the lower-left corner.
Point(1)  = {-20 * mm, 0, 0};
Point(2)  = {-18.5 * mm, 0, 0};
Point(3)  = {-17.5 * mm, 0, 0};
Point(4)  = {-3 * mm, 0, 0};
Point(5)  = {-0.25 * mm, 0, 0};
Point(6)  = {-0.25 * mm, 3 * mm, 0};
Point(7)  = { 0.25 * mm, 3 * mm, 0};
Point(8)  = { 0.25 * mm, 0, 0};
Point(9)  = { 3 * mm, 0, 0};
Point(10) = { 17.5 * mm, 0, 0};
Point(11) = { 18.5 * mm, 0, 0};
Point(12) = { 20 * mm, 0, 0};
Point(13) = { 20 * mm, 10 * mm, 0};
Point(14) = {  2 * mm, 10 * mm, 0};
Point(15) = { -2 * mm, 10 * mm, 0};
Point(16) = {-20 * mm, 10 * mm, 0};
// Upper corners of the zone.
Point(17) = { 3 * mm, 8 * mm, 0};
Point(18) = {-3 * mm, 8 * mm, 0};

Line(1)  = {1, 2};     // bottom, left end
Line(2)  = {2, 3};     // support_left
Line(3)  = {3, 4};     // bottom
Line(4)  = {4, 5};     // bottom, in the zone
Line(5)  = {5, 6};     // notch, left face
Line(6)  = {6, 7};     // notch end
Line(7)  = {7, 8};     // notch, right face
Line(8)  = {8, 9};     // bottom, in the zone
Line(9)  = {9, 10};    // bottom
Line(10) = {10, 11};   // support_right
Line(11) = {11, 12};   // bottom, right end
Line(12) = {12, 13};   // right end of the beam
Line(13) = {13, 14};   // top
Line(14) = {14, 15};   // top, under the striker
Line(15) = {15, 16};   // top
Line(16) = {16, 1};    // left end of the beam
Line(17) = {9, 17};    // zone, right side
Line(18) = {17, 18};   // zone, top side
Line(19) = {18, 4};    // zone, left side

Curve Loop(1) = {4, 5, 6, 7, 8, 17, 18, 19};                          // zone
Curve Loop(2) = {1, 2, 3, -19, -18, -17, 9, 10, 11, 12, 13, 14, 15, 16};   // beam around the zone
Plane Surface(1) = {1};
Plane Surface(2) = {2};

// Striker: points of its own, two of them at the same place as points 14 and 15.
Point(21) = {-2 * mm, 10 * mm, 0};
Point(22) = { 2 * mm, 10 * mm, 0};
Point(23) = { 2 * mm, 16 * mm, 0};
Point(24) = {-2 * mm, 16 * mm, 0};
Line(21) = {21, 22};   // striker_face
Line(22) = {22, 23};
Line(23) = {23, 24};   // striker_top
Line(24) = {24, 21};
Curve Loop(3) = {21, 22, 23, 24};
Plane Surface(3) = {3};

Physical Surface("zone") = {1};
Physical Surface("beam") = {2};
Physical Surface("striker") = {3};
Physical Curve("support_left") = {2};
Physical Curve("support_right") = {10};
Physical Curve("beam_top") = {13, 14, 15};
Physical Curve("striker_face") = {21};
Physical Curve("striker_top") = {23};
