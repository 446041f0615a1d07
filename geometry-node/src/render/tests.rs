//! The renderer's shortcuts against the plain arithmetic they replace, and culling against no
//! culling.

use super::raster::{ceil_isize, floor_non_negative};
use super::srgb::{linear_to_srgb, linear_to_srgb_fast, srgb_table};
use super::*;
use crate::views::{EntityTable, FrameBuilder, View};
use testkit::fixtures::BoxModel;

#[test]
fn the_srgb_steps_give_the_bytes_of_the_curve() {
    let table = srgb_table();
    let steps = &table.steps;
    let mut c = 0.0f32;
    // Every value near every step, and a dense sweep of [0, 1].
    for &t in steps.iter() {
        for x in [
            t,
            f32::from_bits(t.to_bits().saturating_sub(1)),
            f32::from_bits(t.to_bits() + 1),
        ] {
            assert_eq!(linear_to_srgb_fast(x, table), linear_to_srgb(x), "{x}");
        }
    }
    while c <= 1.0 {
        assert_eq!(linear_to_srgb_fast(c, table), linear_to_srgb(c), "{c}");
        c += 1.0 / 3_000_017.0;
    }
    for x in [-1.0, 2.0, f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        assert_eq!(linear_to_srgb_fast(x, table), linear_to_srgb(x), "{x}");
    }
}

#[test]
fn the_bounds_round_as_floor_and_ceil() {
    let mut values = vec![
        0.0f32,
        -0.0,
        0.5,
        -0.5,
        1.0,
        -1.0,
        1.5,
        -1.5,
        799.999,
        8_388_607.5,
        8_388_608.0,
        1e12,
        -1e12,
        f32::MAX,
        f32::MIN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
    ];
    let mut x = -3000.0f32;
    while x < 3000.0 {
        values.push(x);
        x += 0.173;
    }
    for v in values {
        assert_eq!(floor_non_negative(v), v.floor().max(0.0) as usize, "{v}");
        assert_eq!(ceil_isize(v), v.ceil() as isize, "{v}");
    }
}

#[test]
fn skipping_hidden_triangles_leaves_the_picture_unchanged() {
    // The topology view of a fully split block: most of its triangles are hidden.
    let block = BoxModel::new(8, 6, 4, 0.01);
    let entities = EntityTable::from_model(&block.model_masses(), block.entity_count()).unwrap();
    let mut b = FrameBuilder::new(View::Topology, block.edge);
    let mesh = b
        .build(
            &block.fully_split_faces(),
            &block.rest_positions(),
            &entities,
        )
        .unwrap()
        .clone();
    let options = RenderOptions {
        width: 320,
        height: 240,
        supersample: 2,
    };
    let culled = Renderer::new(options).render(&mesh);
    let mut all = Renderer::new(options);
    all.raster.no_culling = true;
    assert!(culled == all.render(&mesh), "culling changed the picture");
    // Not a blank picture: the block covers part of it (the background is one colour a
    // row, and the framing leaves the first column to it).
    let covered = (0..culled.height)
        .flat_map(|y| (0..culled.width).map(move |x| (x, y)))
        .filter(|&(x, y)| culled.pixel(x, y) != culled.pixel(0, y))
        .count();
    assert!(covered > 10_000, "{covered}");
}

#[test]
fn pictures_keep_their_bytes() {
    // A block cut across x, its right half dropped and tilted, in the geometry view; and the topology
    // view of it fully split. Their pixels' digests, pinned: a change of the rasterizer that
    // moves a pixel must say why (`blake3` of the RGB rows).
    let block = BoxModel::new(8, 6, 4, 0.01);
    let entities = EntityTable::from_model(&block.model_masses(), block.entity_count()).unwrap();
    // Cells 4..8 along x are the right half, which drops and tilts away from the cut.
    let bent = block.positions_with(|e, p| {
        if block.cell(e)[0] < 4 {
            return p;
        }
        let x = p[0] - 0.04;
        [p[0] + 0.006, p[1], p[2] - 0.004 - 0.3 * x]
    });
    let options = RenderOptions {
        width: 320,
        height: 240,
        supersample: 2,
    };
    let mut digests = Vec::new();
    for (view, faces) in [
        (View::Geometry, block.split_plane_faces(4)),
        (View::Topology, block.fully_split_faces()),
    ] {
        let mut b = FrameBuilder::new(view, block.edge);
        let mesh = b.build(&faces, &bent, &entities).unwrap().clone();
        let image = Renderer::new(options).render(&mesh);
        digests.push(blake3::hash(&image.rgb).to_hex().to_string());
    }
    assert_eq!(
        digests,
        [
            "2f4c506dd1da72f8b579d5c61e6e93e2b80b19e006648d683dd0c58b0c0d63f3",
            "ab17c81548bf368973cad6d651b448c38db2bd36ee283dd1e06f1b2837532d76",
        ]
    );
}

#[test]
fn passing_over_the_back_faces_of_closed_cells_leaves_the_picture_unchanged() {
    // The topology view of a fully split block whose right half dropped and tilted, and of the
    // same block with one visible entity turned inside out (mirrored along x about its centre).
    let block = BoxModel::new(8, 6, 4, 0.01);
    let entities = EntityTable::from_model(&block.model_masses(), block.entity_count()).unwrap();
    let inverted = block.entity(2, 1, 3);
    let options = RenderOptions {
        width: 320,
        height: 240,
        supersample: 2,
    };
    let covered = |image: &Image| -> Vec<bool> {
        (0..image.height)
            .flat_map(|y| (0..image.width).map(move |x| (x, y)))
            .map(|(x, y)| image.pixel(x, y) != image.pixel(0, y))
            .collect()
    };
    for turn_inside_out in [false, true] {
        let positions = block.positions_with(|e, p| {
            let mut p = p;
            if turn_inside_out && e == inverted {
                let centre = (block.cell(e)[0] as f32 + 0.5) * block.edge;
                p[0] = 2.0 * centre - p[0];
            }
            if block.cell(e)[0] >= 4 {
                let x = p[0] - 0.04;
                p = [p[0] + 0.006, p[1], p[2] - 0.004 - 0.3 * x];
            }
            p
        });
        let mut b = FrameBuilder::new(View::Topology, block.edge);
        let mesh = b
            .build(&block.fully_split_faces(), &positions, &entities)
            .unwrap()
            .clone();
        assert!(mesh.closed_cells);
        let culled = Renderer::new(options).render(&mesh);
        let mut two_sided = mesh.clone();
        two_sided.closed_cells = false;
        let all = Renderer::new(options).render(&two_sided);
        if turn_inside_out {
            // Its far faces show instead of its near ones: other colours, and no hole.
            assert!(culled != all, "the inverted entity is not in the picture");
            assert!(
                covered(&culled) == covered(&all),
                "a hole where a cell is inside out"
            );
        } else {
            assert!(culled == all, "passing over back faces changed the picture");
        }
    }
}
