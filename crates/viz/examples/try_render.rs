// Throwaway: renders fixture episodes for eyeballing. Removed before hand-off.
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let src = vln_viz::Sources::load(
        args[1].as_ref(),
        args[2].as_ref(),
        args.get(5).map(|s| s.as_ref()),
    )
    .unwrap();
    let preds = vln::preds::read_predictions(args[3].as_ref()).unwrap();
    for id in args[4].split(',') {
        let p = vln_viz::find_prediction(args[3].as_ref(), &preds, id).unwrap();
        let ep = src.episode(p).unwrap();
        vln_viz::save_map(&ep.scene, format!("/tmp/viz_{id}.png").as_ref()).unwrap();
        vln_viz::save_map(&ep.scene, format!("/tmp/viz_{id}.svg").as_ref()).unwrap();
    }
}
